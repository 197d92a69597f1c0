"""One picture per agent step, from its trace (nothing is recomputed to show it).

Left: the observation the step was decided on, with segments (green targets, red
non-targets, yellow the chosen object) and the current scene graph. Middle: the executed
action marked on it (GRASP: where and the closing direction; PUSH: start and direction).
Then, when the learned Q-maps chose the action, the best PUSH and GRASP Q-maps over the
observation with their best cells (the chosen one yellow). Right: for a grasp and what
follows it, the placer's similarity map (the best rotation) over the goal image with the
chosen place (green PLACE, yellow BUFFER, red BIN).
"""

from __future__ import annotations

import numpy as np

from tamp_rearr.viz.overlays import action_overlay, decision_overlay, placement_overlay, qmap_overlay


def step_panels(trace, goal_heightmap, scale: int = 2) -> dict:
    """Named RGB panels for one `StepTrace`."""
    record, nxt, place = trace.record, trace.sequencing, trace.place
    panels = {}
    kind = record.action["kind"]
    if nxt is not None:
        panels["sequencing"] = decision_overlay(nxt.heightmap, nxt.current_segments, nxt.current_graph, nxt.goal_of,
                                                record.decision.get("chosen_segment"), scale=scale,
                                                title=f"step {record.step}: scene graph, chosen object")
        panels["action"] = action_overlay(nxt.heightmap, record.action, scale=scale,
                                          title=f"{kind}: {'success' if record.success else record.reason[:40]}")
    q = getattr(trace, "qmaps", None)
    if nxt is not None and q is not None:
        from tamp_rearr.policy.nets import coarse_grid

        net_grid = coarse_grid(nxt.heightmap.grid)
        for k in ("PUSH", "GRASP"):
            panels[f"q_{k.lower()}"] = qmap_overlay(nxt.heightmap, q, k, net_grid, scale=scale,
                                                    title=f"best {k} Q-map" + (" (chosen)" if q.kind == k else ""))
    if place is not None:
        panels["placement"] = placement_overlay(goal_heightmap, place.similarity_map, place.summary(), scale=scale,
                                                title=f"placer on the goal image: {place.kind}")
    return panels


def step_image(trace, goal_heightmap, scale: int = 2) -> np.ndarray:
    """The panels of one step side by side."""
    panels = list(step_panels(trace, goal_heightmap, scale).values())
    if not panels:
        return np.zeros((10, 10, 3), np.uint8)
    h = max(p.shape[0] for p in panels)
    padded = [np.pad(p, ((0, h - p.shape[0]), (0, 6), (0, 0)), constant_values=255) for p in panels]
    return np.concatenate(padded, axis=1)
