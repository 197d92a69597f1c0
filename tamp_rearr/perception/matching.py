"""Goal matching (target classification): which goal object is each segmented object?

Each current segment is compared with each goal segment by appearance (hue-saturation
histogram, Bhattacharyya distance) and shape (height, footprint extents; areas are left out
because clutter hides parts of objects). The assignment that minimises the total cost
(Hungarian) pairs them; a pair costing more than `max_cost` is refused, and a current
object left without a goal object is "not in the goal": a non-target, to be discarded.

A refused pair is still taken when it is distinctive: both left over, cheaper than
`DISTINCT_COST`, and at most half the cost of any other pairing either side could make.
The camera sees objects near the edge of the view partly from the side (a can's label
instead of its lid), which costs a real pair more than `max_cost`, while a wrong pair
rarely stands out from both its row and its column by that margin.

A policy that remembers where goal objects were (`remembered`: goal index -> a heightmap
cell on the object, from an earlier match or from where it placed the object) keeps those
identities: a segment left without a goal object that covers the remembered cell of a goal
object nobody claimed takes it, up to `TRACK_COST`. An object placed turned, or seen anew
from the side after its neighbours moved, can cost its true pair more than `max_cost`; the
agent binned potted meat cans, targets, that way (16-20 objects, selective with swaps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp_rearr.perception.segmentation import Segment

MAX_COST = 0.55
DISTINCT_COST = 0.8
DISTINCT_RATIO = 2.0  # every other pairing of either side costs at least this many times more
TRACK_COST = 1.0  # a remembered object keeps its goal object up to this pair cost
TRACK_REACH_CELLS = 5  # the remembered cell lies on the segment's mask or this near it (1 cm at 2 mm cells)


def _bhattacharyya(p: np.ndarray, q: np.ndarray) -> float:
    bc = float(np.sum(np.sqrt(np.clip(p, 0, None) * np.clip(q, 0, None))))
    return float(np.sqrt(max(0.0, 1.0 - bc)))


def pair_cost(a: Segment, b: Segment) -> float:
    colour = _bhattacharyya(a.color_hist, b.color_hist)
    height = abs(a.max_height - b.max_height) / max(a.max_height, b.max_height, 0.02)
    extent = abs(a.axes[1] - b.axes[1]) / max(a.axes[1], b.axes[1], 0.02)
    rgb = np.linalg.norm(np.subtract(a.mean_color, b.mean_color)) / 255.0
    return colour + 0.35 * height + 0.2 * extent + 0.3 * rgb


@dataclass(frozen=True)
class Matching:
    goal_of: dict  # current segment index -> goal segment index, or None (a non-target)
    costs: np.ndarray  # current x goal pair costs
    tracked: frozenset = frozenset()  # current segment indices that kept a remembered goal object

    @property
    def targets(self) -> list[int]:
        return [c for c, g in self.goal_of.items() if g is not None]

    @property
    def non_targets(self) -> list[int]:
        return [c for c, g in self.goal_of.items() if g is None]


def match_to_goal(current: list[Segment], goal: list[Segment], max_cost: float = MAX_COST,
                  remembered: dict | None = None) -> Matching:
    from scipy.optimize import linear_sum_assignment

    costs = np.array([[pair_cost(c, g) for g in goal] for c in current]).reshape(len(current), len(goal))
    goal_of = {c.index: None for c in current}
    tracked = set()
    if len(current) and len(goal):
        rows, cols = linear_sum_assignment(costs)
        for r, c in zip(rows, cols):
            if costs[r, c] <= max_cost:
                goal_of[current[r].index] = goal[c].index
        taken = set(goal_of.values())
        for c, cell in (remembered or {}).items():
            col = next((j for j, g in enumerate(goal) if g.index == c), None)
            if col is None or c in taken:
                continue
            near = [r for r, s in enumerate(current) if goal_of[s.index] is None and costs[r, col] <= TRACK_COST
                    and _reach(s.mask, cell) <= TRACK_REACH_CELLS]
            if near:
                r = min(near, key=lambda r: costs[r, col])
                goal_of[current[r].index] = c
                taken.add(c)
                tracked.add(current[r].index)
        for r, c in np.ndindex(*costs.shape):  # at most one distinctive pair per row and column
            if goal_of[current[r].index] is None and goal[c].index not in taken and _distinctive(costs, r, c):
                goal_of[current[r].index] = goal[c].index
                taken.add(goal[c].index)
    return Matching(goal_of, costs, frozenset(tracked))


def point_on(mask: np.ndarray) -> tuple[int, int]:
    """A cell of the mask near its centroid (the centroid itself may miss a curved object)."""
    rows, cols = np.nonzero(mask)
    k = int(np.argmin(np.hypot(rows - rows.mean(), cols - cols.mean())))
    return int(rows[k]), int(cols[k])


def _reach(mask: np.ndarray, cell) -> float:
    """Cells from `cell` to the nearest cell of the mask (0 on it)."""
    r, c = int(cell[0]), int(cell[1])
    if 0 <= r < mask.shape[0] and 0 <= c < mask.shape[1] and mask[r, c]:
        return 0.0
    rows, cols = np.nonzero(mask)
    return float(np.min(np.hypot(rows - r, cols - c))) if len(rows) else np.inf


def _distinctive(costs: np.ndarray, r: int, c: int) -> bool:
    others = np.r_[np.delete(costs[r, :], c), np.delete(costs[:, c], r)]
    return bool(costs[r, c] <= DISTINCT_COST and (others.size == 0 or others.min() >= DISTINCT_RATIO * costs[r, c]))
