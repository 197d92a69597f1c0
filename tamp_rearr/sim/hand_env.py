"""An environment with the gantry hand instead of the arm: GRASP, PUSH and DISCARD only.

What the Q-network's training and its cheap benchmark act in (the Panda's `SimEnv` is the
full system's). Same world, cameras, object pool and success signals as `SimEnv`; DISCARD
takes the held object out of the scene (as if dropped in the bin) without the trip there.
Objects pushed out of the workspace or off the table are taken away and counted as lost.
"""

from __future__ import annotations

import time
from dataclasses import asdict

from tamp_rearr.config import Scenario
from tamp_rearr.sim.env import Action, StepRecord, budget_left, push_signal


class HandEnv:
    def __init__(self, scenario: Scenario):
        from tamp_rearr.motion.hand_primitives import HandPrimitives
        from tamp_rearr.sim.episode import EpisodeGenerator

        self.scenario = scenario
        self.generator = EpisodeGenerator(scenario, robot="gantry_hand")
        self.world = self.generator.world
        self.hand = HandPrimitives(self.world, scenario.motion)
        self.episode = None
        self.held: str | None = None
        self.log: list[StepRecord] = []
        self.lost: list[str] = []

    def reset(self, index: int):
        self.episode = self.generator.generate(index)
        self.held, self.log, self.lost = None, [], []
        return self.episode.initial

    def observe(self):
        return self.world.render()

    @property
    def holding(self) -> bool:
        return self.held is not None

    @property
    def budget_left(self) -> int:
        return budget_left(self.log, self.scenario.step_budget)

    def objects_left(self) -> list[str]:
        return list(self.world.in_scene())

    def execute(self, action: Action, decision: dict | None = None) -> StepRecord:
        start = time.perf_counter()
        m = self.scenario.motion
        changed = None
        if action.kind == "GRASP":
            out = self.hand.grasp(action.x, action.y, action.z, action.theta)
            # The paper's grasp signal: the jaw, closed and lifted, is held open by an object.
            success = out.closed and out.finger_width > m.grasp_width_threshold
            self.held = out.held if success else None
            if not success:
                self.hand.drop_held(None)
        elif action.kind == "PUSH":
            before = self.world.render().depth
            out = self.hand.push(action.x, action.y, action.theta)
            changed, success = push_signal(before, self.world.render().depth, m)
        elif action.kind == "DISCARD":
            self.hand.drop_held(self.held)
            out, success = None, self.held is not None
            self.held = None
        else:
            raise ValueError(f"the gantry hand does {action.kind!r} not; it does GRASP, PUSH and DISCARD")
        self._take_away_lost()
        record = StepRecord(step=len(self.log), action=asdict(action), executed=True, success=bool(success),
                            reason=out.reason if out is not None else "taken out of the scene",
                            finger_width=self.world.finger_width() if out is None else out.finger_width,
                            depth_changed_pixels=changed, sim_time=0.0 if out is None else float(out.sim_time),
                            wall_time=time.perf_counter() - start, decision=dict(decision or {}))
        self.log.append(record)
        return record

    def _take_away_lost(self) -> None:
        w = self.scenario.world
        gone = []
        for name in self.world.in_scene():
            if name == self.held:
                continue
            p = self.world.planar_pose(name)
            if p.z < -0.05 or not (w.workspace_x[0] <= p.x <= w.workspace_x[1]
                                   and w.workspace_y[0] <= p.y <= w.workspace_y[1]):
                gone.append(name)
        if gone:
            self.world.park(gone)
            self.lost.extend(gone)
