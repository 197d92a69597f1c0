"""The turn that lays an object's mask onto its goal mask, from the two images alone.

Centroids line up; the current mask is turned about its centroid in small steps, and each
turn is scored by the overlap (intersection over union) of the turned cells with the goal
mask. A long tool's handle and blade make its mask asymmetric end for end, which the
overlap sees and a principal axis does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STEP = np.radians(5.0)


@dataclass(frozen=True)
class Registration:
    turns: np.ndarray  # (K,) rad, 0 .. 2 pi
    overlap: np.ndarray  # (K,) IoU of the turned current mask with the goal mask

    @property
    def best(self) -> float:
        return float(self.turns[int(np.argmax(self.overlap))])

    @property
    def best_overlap(self) -> float:
        return float(self.overlap.max())

    def overlap_at(self, turn: float) -> float:
        k = int(np.round((turn % (2 * np.pi)) / STEP)) % len(self.turns)
        return float(self.overlap[k])


def register(current_mask: np.ndarray, goal_mask: np.ndarray) -> Registration:
    """Overlap of the current mask turned by each multiple of STEP about its centroid (a world
    turn, +x towards +y) with the goal mask, centroids coinciding. Masks are [row, col] =
    [y, x] cells of one grid."""
    turns = np.arange(0.0, 2 * np.pi - 1e-9, STEP)
    if not current_mask.any() or not goal_mask.any():
        return Registration(turns, np.zeros(len(turns)))
    cur = _centred(current_mask)
    goal = _centred(goal_mask)
    half = max(cur.shape[0], goal.shape[0]) // 2
    cur, goal = _pad(cur, half), _pad(goal, half)
    # Each goal-window cell looks up where it came from in the current window (inverse turn),
    # so the turned mask has no holes.
    v, u = np.mgrid[-half:half + 1, -half:half + 1]
    n_goal = int(goal.sum())
    overlap = np.zeros(len(turns))
    for k, t in enumerate(turns):
        c, s = np.cos(t), np.sin(t)
        x = np.round(c * u + s * v).astype(int) + half
        y = np.round(-s * u + c * v).astype(int) + half
        ok = (x >= 0) & (x < 2 * half + 1) & (y >= 0) & (y < 2 * half + 1)
        turned = np.zeros_like(goal)
        turned[ok] = cur[y[ok], x[ok]]
        inter = int((turned & goal).sum())
        overlap[k] = inter / max(int(turned.sum()) + n_goal - inter, 1)
    return Registration(turns, overlap)


def _centred(mask: np.ndarray) -> np.ndarray:
    """The mask in a square window of odd side centred on its centroid, with room to turn."""
    rows, cols = np.nonzero(mask)
    r0, c0 = rows.mean(), cols.mean()
    half = int(np.ceil(np.hypot(rows - r0, cols - c0).max())) + 2
    out = np.zeros((2 * half + 1, 2 * half + 1), bool)
    out[np.round(rows - r0).astype(int) + half, np.round(cols - c0).astype(int) + half] = True
    return out


def _pad(window: np.ndarray, half: int) -> np.ndarray:
    extra = half - window.shape[0] // 2
    return np.pad(window, extra) if extra > 0 else window
