"""Object footprints on the table: convex hulls, placed at a planar pose, and overlap."""

from __future__ import annotations

import numpy as np


def place(footprint: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """The model-frame footprint (K x 2) moved to (x, y) and turned by yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    return footprint @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise 2-D convex hull (monotone chain)."""
    pts = sorted(set(map(tuple, np.round(points, 6))))
    if len(pts) < 3:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _axes(poly: np.ndarray) -> np.ndarray:
    edges = np.concatenate([poly[1:], poly[:1]]) - poly
    normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
    lengths = np.sqrt((normals ** 2).sum(axis=1))
    keep = lengths > 1e-12
    return normals[keep] / lengths[keep, None]


def overlap(a: np.ndarray, b: np.ndarray, gap: float = 0.0) -> bool:
    """True when convex polygons a and b come closer than `gap` along every separating axis
    (the separating-axis test; with gap > 0 it is conservative near corners, which is the
    safe side for sampling collision-free poses). All axes are projected at once: layout
    sampling for 20-object scenes spends most of its time here."""
    axes = np.concatenate([_axes(a), _axes(b)]).T
    pa, pb = a @ axes, b @ axes
    separated = (pa.max(axis=0) + gap <= pb.min(axis=0)) | (pb.max(axis=0) + gap <= pa.min(axis=0))
    return not separated.any()


def inside(poly: np.ndarray, x_range, y_range, margin: float = 0.0) -> bool:
    """True when the polygon lies within the axis-aligned bounds, `margin` inside them."""
    return bool(poly[:, 0].min() >= x_range[0] + margin and poly[:, 0].max() <= x_range[1] - margin
                and poly[:, 1].min() >= y_range[0] + margin and poly[:, 1].max() <= y_range[1] - margin)


def long_axis(footprint: np.ndarray) -> float:
    """Direction (rad, in [0, pi)) along which the footprint is longest, in its own frame."""
    angles = np.radians(np.arange(0.0, 180.0, 1.0))
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    spans = np.ptp(np.asarray(footprint) @ directions.T, axis=0)
    return float(angles[int(np.argmax(spans))])


def narrowest_width(points: np.ndarray) -> float:
    """The outline's least width (m): the smallest span of the points across one of their
    convex hull's edges (the rotating-calipers minimum)."""
    hull = convex_hull(np.asarray(points, float))
    if len(hull) < 3:
        return 0.0
    return float(np.ptp(hull @ _axes(hull).T, axis=0).min())
