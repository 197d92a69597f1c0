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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp_rearr.perception.segmentation import Segment

MAX_COST = 0.55
DISTINCT_COST = 0.8
DISTINCT_RATIO = 2.0  # every other pairing of either side costs at least this many times more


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

    @property
    def targets(self) -> list[int]:
        return [c for c, g in self.goal_of.items() if g is not None]

    @property
    def non_targets(self) -> list[int]:
        return [c for c, g in self.goal_of.items() if g is None]


def match_to_goal(current: list[Segment], goal: list[Segment], max_cost: float = MAX_COST) -> Matching:
    from scipy.optimize import linear_sum_assignment

    costs = np.array([[pair_cost(c, g) for g in goal] for c in current]).reshape(len(current), len(goal))
    goal_of = {c.index: None for c in current}
    if len(current) and len(goal):
        rows, cols = linear_sum_assignment(costs)
        for r, c in zip(rows, cols):
            if costs[r, c] <= max_cost:
                goal_of[current[r].index] = goal[c].index
        taken = set(goal_of.values())
        for r, c in np.ndindex(*costs.shape):  # at most one distinctive pair per row and column
            if goal_of[current[r].index] is None and goal[c].index not in taken and _distinctive(costs, r, c):
                goal_of[current[r].index] = goal[c].index
                taken.add(goal[c].index)
    return Matching(goal_of, costs)


def _distinctive(costs: np.ndarray, r: int, c: int) -> bool:
    others = np.r_[np.delete(costs[r, :], c), np.delete(costs[:, c], r)]
    return bool(costs[r, c] <= DISTINCT_COST and (others.size == 0 or others.min() >= DISTINCT_RATIO * costs[r, c]))
