"""RGB-D images to top-down heightmaps over the workspace (as VPG does).

The grid covers the workspace at `resolution` metres per cell and is indexed [row, col] =
[y, x]: row 0 is the workspace's smallest y, col 0 its smallest x. `HeightmapGrid` is the
one place that converts between cells and world coordinates; everything else uses it.

Every depth pixel is back-projected through the camera intrinsics and pose into the world;
each cell keeps its highest point (height above the table, and that point's colour). Cells
that no pixel fell into (the camera's pixels are ~1.4 mm at the table, the cells 2 mm, but
steep sides leave gaps) are filled from their nearest filled neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tamp_rearr.types import Observation


@dataclass(frozen=True)
class HeightmapGrid:
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    resolution: float

    @property
    def shape(self) -> tuple[int, int]:
        return (int(round((self.y_range[1] - self.y_range[0]) / self.resolution)),
                int(round((self.x_range[1] - self.x_range[0]) / self.resolution)))

    def to_world(self, row, col):
        """Cell centre(s) to world (x, y)."""
        row, col = np.asarray(row, dtype=float), np.asarray(col, dtype=float)
        return (self.x_range[0] + (col + 0.5) * self.resolution, self.y_range[0] + (row + 0.5) * self.resolution)

    def to_cell(self, x, y):
        """World (x, y) to the (row, col) of the cell holding it (may lie outside the grid)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return (np.floor((y - self.y_range[0]) / self.resolution).astype(int),
                np.floor((x - self.x_range[0]) / self.resolution).astype(int))

    def inside(self, row, col) -> np.ndarray:
        h, w = self.shape
        row, col = np.asarray(row), np.asarray(col)
        return (row >= 0) & (row < h) & (col >= 0) & (col < w)

    @staticmethod
    def for_world(world_config) -> "HeightmapGrid":
        return HeightmapGrid(tuple(world_config.workspace_x), tuple(world_config.workspace_y),
                             world_config.heightmap_resolution)


@dataclass(frozen=True)
class Heightmap:
    """color: (H, W, 3) uint8; height: (H, W) float32 metres above the table (>= 0);
    label: (H, W) int32 render labels (for the oracle segmenter only)."""

    grid: HeightmapGrid
    color: np.ndarray = field(repr=False)
    height: np.ndarray = field(repr=False)
    label: np.ndarray = field(repr=False)
    # Cells that a depth pixel fell into (the rest were filled from a neighbour: gaps between
    # pixels, and the shadows tall objects cast away from the camera). None: not recorded.
    observed: np.ndarray | None = field(default=None, repr=False)


def back_project(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """World points (N x 3) of every valid depth pixel, and their pixel indices (N,)."""
    depth = obs.depth
    valid = depth > 0
    v, u = np.nonzero(valid)
    z = depth[valid].astype(np.float64)
    K = obs.K
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    pts_c = np.stack([x, y, z, np.ones_like(z)], axis=1)
    pts_w = pts_c @ obs.X_WC.T
    return pts_w[:, :3], v * depth.shape[1] + u


def make_heightmap(obs: Observation, grid: HeightmapGrid) -> Heightmap:
    h, w = grid.shape
    pts, flat = back_project(obs)
    row, col = grid.to_cell(pts[:, 0], pts[:, 1])
    keep = grid.inside(row, col)
    row, col, z, flat = row[keep], col[keep], np.maximum(pts[keep, 2], 0.0), flat[keep]
    cell = row * w + col
    # Highest point per cell: sort by height, the last write per cell wins.
    order = np.argsort(z, kind="stable")
    cell, z, flat = cell[order], z[order], flat[order]
    height = np.full(h * w, np.nan, dtype=np.float32)
    height[cell] = z
    color = np.zeros((h * w, 3), dtype=np.uint8)
    color[cell] = obs.rgb.reshape(-1, 3)[flat]
    label = np.zeros(h * w, dtype=np.int32)
    label[cell] = obs.label.reshape(-1)[flat]
    height, color, label = height.reshape(h, w), color.reshape(h, w, 3), label.reshape(h, w)
    missing = np.isnan(height)
    if missing.any():
        height, color, label = _fill_nearest(missing, height, color, label)
    return Heightmap(grid, color, height.astype(np.float32), label, observed=~missing)


def _fill_nearest(missing, *maps):
    """Fill the missing cells of every map from the nearest filled cell."""
    from scipy.ndimage import distance_transform_edt

    _, (ri, ci) = distance_transform_edt(missing, return_indices=True)
    return tuple(m[ri, ci] for m in maps)
