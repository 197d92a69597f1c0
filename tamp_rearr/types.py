"""Small immutable values that cross package boundaries."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Observation:
    """What the statically mounted RGB-D camera saw.

    rgb: (H, W, 3) uint8; depth: (H, W) float32 metres along the optical axis, with 0 where
    nothing was in range; label: (H, W) int32 render labels, read only by the oracle
    segmenter; K: 3x3 intrinsics; X_WC: 4x4 camera pose in the world (z along the view).
    """

    rgb: np.ndarray = field(repr=False)
    depth: np.ndarray = field(repr=False)
    label: np.ndarray = field(repr=False)
    K: np.ndarray = field(repr=False)
    X_WC: np.ndarray = field(repr=False)
    time: float = 0.0


@dataclass(frozen=True)
class PlanarPose:
    """An object resting on the table: position of its model frame and yaw about world z."""

    x: float
    y: float
    z: float
    yaw: float

    def as_list(self) -> list[float]:
        return [self.x, self.y, self.z, self.yaw]
