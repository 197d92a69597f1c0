"""Scene graphs over segmented objects (paper section 3.3), as networkx graphs.

Vertices: one `robot` vertex (at the robot base, the origin of the world) and one per
segmented object. Each vertex carries `label` (what graph edit distance compares: "robot",
"goal:K" for an object matched to goal object K, "none" for an object not in the goal),
`xy` (world position), `segment` (its index) and, for objects, `at_goal`.

- `accessibility_graph`: Algorithm 1. Starting from the robot vertex, an unreached object
  joins the graph through the first reached vertex (nearest first) from which the straight
  end-effector path to it is free: no other object's cell lies within half the gripper's
  width of the segment between them. Growing outward layer by layer, an object boxed in by
  others is reached only through one of its blockers.
- `position_graph`: basic spatial relations: objects whose centres lie within `radius` are
  linked, and the robot links to the object nearest to it.
- `empty_graph`: the vertices alone ("none", and the "unsequenced" baseline, which does not
  run Algorithm 2 on it: graphs/sequencing.py).
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from tamp_rearr.perception.heightmap import Heightmap
from tamp_rearr.perception.segmentation import Segment

ROBOT = "robot"
ROBOT_XY = (0.0, 0.0)
# Width of the swept end-effector corridor: the closed fingertips are 2.2 cm wide; 4 cm
# leaves room for the positioning error of a push or an approach.
GRIPPER_WIDTH = 0.04
POSITION_RADIUS = 0.12


def _base_graph(segments: list[Segment], goal_of: dict | None, at_goal: set | None = None) -> nx.Graph:
    g = nx.Graph()
    g.add_node(ROBOT, label="robot", xy=ROBOT_XY, segment=None, at_goal=False)
    for s in segments:
        goal = None if goal_of is None else goal_of.get(s.index)
        label = f"goal:{s.index}" if goal_of is None else ("none" if goal is None else f"goal:{goal}")
        g.add_node(s.index, label=label, xy=s.world_xy, segment=s.index,
                   at_goal=bool(at_goal and s.index in at_goal))
    return g


def _occupied_points(hm: Heightmap, segments: list[Segment]):
    """World (x, y) of every segmented cell and the segment it belongs to."""
    xs, ys, owner = [], [], []
    for s in segments:
        # Every other cell (a 4 mm lattice at 2 mm cells) is ample for a 4 cm corridor.
        sub = np.zeros_like(s.mask)
        sub[::2, ::2] = s.mask[::2, ::2]
        rows, cols = np.nonzero(sub if sub.any() else s.mask)
        x, y = hm.grid.to_world(rows, cols)
        xs.append(x)
        ys.append(y)
        owner.append(np.full(len(rows), s.index))
    if not xs:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    return np.stack([np.concatenate(xs), np.concatenate(ys)], axis=1), np.concatenate(owner)


def path_is_free(points: np.ndarray, owner: np.ndarray, a, b, ends: tuple, width: float = GRIPPER_WIDTH) -> bool:
    """True when no occupied point (other than the two end objects') lies within width / 2 of
    the straight segment from a to b."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    others = ~np.isin(owner, [e for e in ends if e != ROBOT])
    p = points[others]
    if len(p) == 0:
        return True
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    closest = a + t[:, None] * ab
    return bool(np.min(np.linalg.norm(p - closest, axis=1)) > width / 2)


def accessibility_graph(hm: Heightmap, segments: list[Segment], goal_of: dict | None = None,
                        at_goal: set | None = None, width: float = GRIPPER_WIDTH) -> nx.Graph:
    g = _base_graph(segments, goal_of, at_goal)
    points, owner = _occupied_points(hm, segments)
    xy = {n: np.asarray(d["xy"]) for n, d in g.nodes(data=True)}
    reached = [ROBOT]
    waiting = [s.index for s in segments]
    while waiting:
        added = []
        for v in sorted(waiting, key=lambda n: np.linalg.norm(xy[n] - np.asarray(ROBOT_XY))):
            # The nearest reached vertex with a free straight path becomes its parent.
            for u in sorted(reached, key=lambda n: np.linalg.norm(xy[n] - xy[v])):
                if path_is_free(points, owner, xy[u], xy[v], (u, v), width):
                    g.add_edge(u, v)
                    added.append(v)
                    break
        if not added:
            break  # the rest cannot be reached at all: they stay, without edges
        reached += added
        waiting = [v for v in waiting if v not in added]
    return g


def position_graph(segments: list[Segment], goal_of: dict | None = None, at_goal: set | None = None,
                   radius: float = POSITION_RADIUS) -> nx.Graph:
    g = _base_graph(segments, goal_of, at_goal)
    for i, a in enumerate(segments):
        for b in segments[i + 1:]:
            if np.hypot(a.world_xy[0] - b.world_xy[0], a.world_xy[1] - b.world_xy[1]) <= radius:
                g.add_edge(a.index, b.index)
    if segments:
        nearest = min(segments, key=lambda s: np.hypot(*np.subtract(s.world_xy, ROBOT_XY)))
        g.add_edge(ROBOT, nearest.index)
    return g


def empty_graph(segments: list[Segment], goal_of: dict | None = None, at_goal: set | None = None) -> nx.Graph:
    return _base_graph(segments, goal_of, at_goal)


def build_graph(kind: str, hm: Heightmap, segments: list[Segment], goal_of: dict | None = None,
                at_goal: set | None = None) -> nx.Graph:
    if kind == "accessibility":
        return accessibility_graph(hm, segments, goal_of, at_goal)
    if kind == "position":
        return position_graph(segments, goal_of, at_goal)
    if kind in ("none", "unsequenced"):
        return empty_graph(segments, goal_of, at_goal)
    raise ValueError(f"unknown scene graph {kind!r}; expected accessibility, position, none or unsequenced")
