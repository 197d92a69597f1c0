"""What the rest of the system knows about one object model, wherever it came from."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class ObjectModel:
    """One rigid object that episodes can place on the table.

    The model frame rests upright: z up, and `bottom_z` is the model-frame height of its
    lowest collision point, so the object stands on the table at z = -bottom_z.
    `footprint` is the convex hull (K x 2, counter-clockwise) of its collision geometry
    projected on the model frame's xy plane. `symmetry` is the order of its yaw symmetry:
    1 none, 2 half-turn (a box), 4 quarter-turn (a cube), 0 any yaw (an upright can).
    """

    name: str
    sdf: Path
    mass: float
    footprint: np.ndarray = field(repr=False)
    bottom_z: float
    height: float
    symmetry: int = 1
    split: str = "all"
    source: str = "builtin"
    # Hollow (a mug, a bowl): grasped at the rim rather than across the body.
    hollow: bool = False
    # Centre of mass in the model frame (x, y, z): where a grasp balances it. Held by two
    # finger pads anywhere else, an object turns about the line between them.
    com: tuple = (0.0, 0.0, 0.0)
    # Extra (name, folder) pairs the parser's PackageMap needs to resolve the file.
    packages: tuple[tuple[str, str], ...] = ()

    @property
    def footprint_area(self) -> float:
        x, y = self.footprint[:, 0], self.footprint[:, 1]
        return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    @property
    def radius(self) -> float:
        """Largest distance of the footprint from the model origin."""
        return float(np.max(np.linalg.norm(self.footprint, axis=1)))
