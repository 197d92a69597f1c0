"""Ground-truth episode metrics, as the paper defines them (section 4.1).

- Task completion: every target within 5 cm of its goal position and every non-target in
  the side bin.
- Position error: mean planar (x, y) distance of the targets to their goals.
- Rotation error: mean yaw error of the targets, modulo each object's yaw symmetry (an
  upright can has none to speak of; a box looks the same after half a turn).
- Planning steps: the number of actions taken.

Beyond the paper: each target's outcome says whether it lies toppled (tilted more than
TOPPLE_TILT from upright; every goal stands upright in its model frame). The paper's
completion test is planar, so a bottle lying on its side within 5 cm of its goal counts as
home; the benchmark lists such completions instead of hiding them.

Internally metres and radians; the result also carries the report units (cm, degrees).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from tamp_rearr.config import WorldConfig
from tamp_rearr.types import PlanarPose

POSITION_TOLERANCE = 0.05  # m, the paper's (and IFOR's) completion tolerance
TOPPLE_TILT = np.radians(45.0)  # rad: tilted more than this from upright, an object lies toppled


def yaw_error(yaw: float, goal_yaw: float, symmetry: int) -> float:
    """Smallest yaw difference (rad) between two poses of an object with the given symmetry
    order (1 none, 2 half-turn, 4 quarter-turn, 0 any)."""
    if symmetry == 0:
        return 0.0
    period = 2 * np.pi / symmetry
    d = np.mod(yaw - goal_yaw, period)
    return float(min(d, period - d))


def in_bin(pose: PlanarPose, world: WorldConfig) -> bool:
    """True when `pose` (an object's centre: `World.centre_pose`) lies inside the bin's walls,
    below their top."""
    (bx, by), (lx, ly, h) = world.bin_center, world.bin_size
    return bool(abs(pose.x - bx) <= lx / 2 and abs(pose.y - by) <= ly / 2 and pose.z <= h + 0.05)


@dataclass(frozen=True)
class ObjectOutcome:
    name: str
    target: bool
    in_bin: bool
    position_error: float | None  # m, targets only
    rotation_error: float | None  # rad, targets only
    placed: bool | None  # target within tolerance
    toppled: bool | None = None  # target lying toppled (None: not known)


@dataclass(frozen=True)
class EpisodeResult:
    completed: bool
    position_error: float | None  # m, mean over targets
    rotation_error: float | None  # rad, mean over targets
    planning_steps: int
    objects: tuple = field(default_factory=tuple)

    @property
    def position_error_cm(self):
        return None if self.position_error is None else 100.0 * self.position_error

    @property
    def rotation_error_deg(self):
        return None if self.rotation_error is None else float(np.degrees(self.rotation_error))

    def to_json(self) -> dict:
        d = asdict(self)
        d["position_error_cm"] = self.position_error_cm
        d["rotation_error_deg"] = self.rotation_error_deg
        return d


def evaluate(spec, final_poses: dict, symmetry: dict, world: WorldConfig, planning_steps: int,
             centres: dict | None = None, tilts: dict | None = None) -> EpisodeResult:
    """Metrics of an episode from the final poses of its objects (name -> PlanarPose: the pose
    of its frame, which the goal poses are given in), where their centres are (name ->
    PlanarPose, for the in-bin test; default: the frames' poses) and how far each is tilted
    from upright (name -> rad; for the targets' `toppled`)."""
    outcomes = []
    for name in spec.objects:
        pose = final_poses[name]
        binned = in_bin((centres or final_poses)[name], world)
        if name in spec.targets:
            goal = spec.goal_poses[name]
            pos = float(np.hypot(pose.x - goal.x, pose.y - goal.y))
            rot = yaw_error(pose.yaw, goal.yaw, symmetry.get(name, 1))
            toppled = None if tilts is None else bool(tilts[name] > TOPPLE_TILT)
            outcomes.append(ObjectOutcome(name, True, binned, pos, rot, pos <= POSITION_TOLERANCE and not binned,
                                          toppled))
        else:
            outcomes.append(ObjectOutcome(name, False, binned, None, None, None))
    targets = [o for o in outcomes if o.target]
    completed = all(o.placed for o in targets) and all(o.in_bin for o in outcomes if not o.target)
    return EpisodeResult(
        completed=completed,
        position_error=float(np.mean([o.position_error for o in targets])) if targets else None,
        rotation_error=float(np.mean([o.rotation_error for o in targets])) if targets else None,
        planning_steps=planning_steps, objects=tuple(outcomes))
