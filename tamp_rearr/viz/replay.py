"""Self-contained Meshcat replays of episodes (Drake's recording, saved as static HTML).

`ReplayRecorder` records the Meshcat animation of the whole episode (arm, objects, bin) and
draws every executed arm trajectory as a line of TCP positions, coloured by primitive; at
the end the recording is published and Drake's `Meshcat.StaticHtml()` writes one HTML file
that opens offline in a browser (the three.js viewer and the meshes are inside it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLOURS = {"GRASP": (0.1, 0.8, 0.2), "PUSH": (0.2, 0.4, 1.0), "PLACE": (1.0, 0.7, 0.0), "DISCARD": (0.9, 0.2, 0.2),
           "RELEASE": (0.6, 0.6, 0.6)}
SAMPLES_PER_TRAJECTORY = 25


class ReplayRecorder:
    def __init__(self, world):
        if world.meshcat is None or world.visualizer is None:
            raise ValueError("a replay needs a world built with Meshcat (SimEnv(scenario, meshcat=Meshcat()))")
        self.world = world
        self.meshcat = world.meshcat
        self.visualizer = world.visualizer

    def start(self) -> None:
        self.visualizer.DeleteRecording()
        self.meshcat.Delete("/plans")
        self.visualizer.StartRecording(set_transforms_while_recording=True)

    def on_step(self, record, trajectories) -> None:
        """Draw the step's executed trajectories (called after each step)."""
        from pydrake.geometry import Rgba

        colour = COLOURS.get(record.action.get("kind"), (1.0, 1.0, 1.0))
        for i, traj in enumerate(trajectories):
            times = np.linspace(traj.start_time(), traj.end_time(), SAMPLES_PER_TRAJECTORY)
            points = self.world.tcp_positions_along([traj.value(t)[:7, 0] for t in times])
            self.meshcat.SetLine(f"/plans/step_{record.step:03d}_{i}", points.T, 2.0, Rgba(*colour, 1.0))

    def finish(self, path: Path) -> Path:
        """Stop, publish and write the replay as one HTML file."""
        self.visualizer.StopRecording()
        self.visualizer.PublishRecording()
        path = Path(path)
        path.write_text(self.meshcat.StaticHtml())
        return path
