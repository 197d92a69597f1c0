"""Collision-free, limit-respecting joint trajectories for the Panda.

`plan_transfer` runs Drake's KinematicTrajectoryOptimization twice: first without collision
constraints (a fast seed), then with a minimum-distance constraint at sample points along
the path, seeded by the first. Velocity and acceleration bounds (a fraction of the Panda's
limits) and a duration cost make the optimiser's B-spline its own time parameterisation.
If that fails, it retries through a safe height (straight up, across, straight down); if
that fails too, the result says why. Nothing here raises for an unreachable goal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from tamp_rearr.motion.ik import IkResult, solve_top_down_ik

# Panda joint velocity limits (URDF) and acceleration limits (Franka datasheet), rad/s, rad/s^2.
V_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
A_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
SPEED_FRACTION = 0.5  # plan at half the limits: gentle on held objects
# An empty hand's transfers (to a pre-grasp pose, back to the observation pose) carry nothing
# that could slip: faster. They were a third of the simulated time of a grasp-and-discard, and
# simulating the clutter beside them is what makes an episode slow.
EMPTY_HAND_SPEED_FRACTION = 0.8
COLLISION_SAMPLES = 24
CHECK_SAMPLES = 60


@dataclass
class Plan:
    success: bool
    trajectory: object | None  # a pydrake Trajectory of the 7 arm joints over [0, duration]
    reason: str
    solve_time: float
    method: str = ""
    details: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return 0.0 if self.trajectory is None else float(self.trajectory.end_time())


def timed_line(q0: np.ndarray, q1: np.ndarray, fraction: float = SPEED_FRACTION):
    """Straight joint-space segment, cubic in time with zero end velocities, slow enough that
    every joint stays within `fraction` of its velocity and acceleration limits."""
    from pydrake.trajectories import PiecewisePolynomial

    delta = np.abs(np.asarray(q1) - np.asarray(q0))
    # A cubic rest-to-rest move peaks at 1.5 d / T in velocity and 6 d / T^2 in acceleration.
    T = max(0.05, float(np.max(1.5 * delta / (fraction * V_MAX))), float(np.sqrt(np.max(6 * delta / (fraction * A_MAX)))))
    zeros = np.zeros((7, 1))
    return PiecewisePolynomial.CubicHermite([0.0, T], np.c_[q0, q1], np.c_[zeros, zeros])


def timed_polyline(points, fraction: float = SPEED_FRACTION, samples_per_piece: int = 8):
    """The joint-space polyline through `points` (the first is the start) played as one
    rest-to-rest move: cubic in time along the path, within `fraction` of every joint's
    velocity and acceleration limits. A chain of timed_lines stops at every waypoint; the
    four-piece straight descent of a grasp took twice as long that way."""
    from pydrake.trajectories import PiecewisePolynomial

    pts = np.asarray(points, dtype=float)
    steps = np.abs(np.diff(pts, axis=0))
    # Path parameter s: seconds at full joint speed, so each joint moves at most V_MAX per unit s.
    lengths = np.max(steps / V_MAX, axis=1)
    keep = np.r_[True, lengths > 1e-9]
    pts, lengths = pts[keep], lengths[lengths > 1e-9]
    if len(pts) < 3:
        return timed_line(pts[0], pts[-1], fraction)
    knots = np.r_[0.0, np.cumsum(lengths)]
    L = knots[-1]
    rate = np.abs(np.diff(pts, axis=0)) / lengths[:, None]  # |dq/ds| on each piece, <= V_MAX
    # s(t) = L (3 tau^2 - 2 tau^3) peaks at 1.5 L / T in speed and 6 L / T^2 in acceleration.
    T = max(0.05, 1.5 * L / fraction, float(np.sqrt(6.0 * L * np.max(rate / A_MAX) / fraction)))
    times = np.linspace(0.0, T, samples_per_piece * (len(pts) - 1) + 1)
    tau = times / T
    s = L * (3 * tau**2 - 2 * tau**3)
    values = np.stack([np.interp(s, knots, pts[:, j]) for j in range(pts.shape[1])])
    zeros = np.zeros((pts.shape[1], 1))
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, values, zeros, zeros)


def concatenate(segments):
    """One trajectory from segments played one after another."""
    from pydrake.trajectories import CompositeTrajectory, PiecewisePolynomial

    shifted, t = [], 0.0
    for seg in segments:
        knots = np.linspace(seg.start_time(), seg.end_time(), 12)
        values = np.column_stack([seg.value(k)[:, 0] for k in knots])
        rates = np.column_stack([seg.EvalDerivative(k, 1)[:, 0] for k in knots])
        shifted.append(PiecewisePolynomial.CubicHermite(knots - knots[0] + t, values, rates))
        t += seg.end_time() - seg.start_time()
    return CompositeTrajectory(shifted) if len(shifted) > 1 else shifted[0]


def path_clearance(scene, trajectory, fingers: np.ndarray, samples: int = CHECK_SAMPLES,
                   skip_ends: float = 0.0) -> float:
    """Smallest robot-to-environment distance along a trajectory (dense check), leaving out
    the first and last `skip_ends` fraction of it (where it may start or end in contact)."""
    t0, t1 = trajectory.start_time(), trajectory.end_time()
    span = t1 - t0
    times = np.linspace(t0 + skip_ends * span, t1 - skip_ends * span, samples)
    return min(scene.min_distance(np.r_[trajectory.value(t)[:, 0], fingers]) for t in times)


def _kto(scene, q0, q1, fingers, min_distance, seed=None, num_control_points=10, fraction=SPEED_FRACTION):
    from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
    from pydrake.planning import KinematicTrajectoryOptimization
    from pydrake.solvers import Solve

    plant = scene.plant
    n = plant.num_positions()
    q0_full, q1_full = np.r_[q0, fingers], np.r_[q1, fingers]
    trajopt = KinematicTrajectoryOptimization(n, num_control_points, 4)
    prog = trajopt.get_mutable_prog()
    trajopt.AddDurationCost(1.0)
    trajopt.AddPathLengthCost(1.0)
    lower, upper = plant.GetPositionLowerLimits().copy(), plant.GetPositionUpperLimits().copy()
    lower[7:], upper[7:] = fingers, fingers
    trajopt.AddPositionBounds(lower, upper)
    vmax = np.r_[fraction * V_MAX, 1e-3, 1e-3]
    trajopt.AddVelocityBounds(-vmax, vmax)
    amax = np.r_[fraction * A_MAX, 1e-3, 1e-3]
    trajopt.AddAccelerationBounds(-amax, amax)
    trajopt.AddDurationConstraint(0.2, 10.0)
    trajopt.AddPathPositionConstraint(q0_full, q0_full, 0.0)
    trajopt.AddPathPositionConstraint(q1_full, q1_full, 1.0)
    zero = np.zeros(n)
    trajopt.AddPathVelocityConstraint(zero, zero, 0.0)
    trajopt.AddPathVelocityConstraint(zero, zero, 1.0)
    if seed is None:
        from pydrake.trajectories import BsplineTrajectory

        straight = np.linspace(q0_full, q1_full, num_control_points).T
        seed = BsplineTrajectory(trajopt.basis(), [straight[:, [i]] for i in range(num_control_points)])
        seed_duration = 2.0
    else:
        seed_duration = seed.end_time()
        seed = _normalised(seed)
    if min_distance is not None:
        constraint = MinimumDistanceLowerBoundConstraint(plant, min_distance, scene.plant_context, None, 0.02)
        for s in np.linspace(0.0, 1.0, COLLISION_SAMPLES)[1:-1]:
            trajopt.AddPathPositionConstraint(constraint, float(s))
    trajopt.SetInitialGuess(seed)
    prog.SetInitialGuess(trajopt.duration(), seed_duration)
    result = Solve(prog)
    if not result.is_success():
        return None, result.get_solution_result().name
    return trajopt.ReconstructTrajectory(result), "ok"


def _normalised(traj):
    """A B-spline over [0, T] re-expressed over [0, 1] (KTO's seed parameter)."""
    from pydrake.trajectories import BsplineTrajectory
    from pydrake.math import BsplineBasis

    basis = traj.basis()
    T = traj.end_time()
    knots = np.array(basis.knots()) / T
    return BsplineTrajectory(BsplineBasis(basis.order(), knots), traj.control_points())


def _arm_only(traj):
    """Keep the 7 arm joints of a 9-joint trajectory."""
    from pydrake.trajectories import PiecewisePolynomial

    knots = np.linspace(traj.start_time(), traj.end_time(), max(12, int(traj.end_time() / 0.05)))
    values = np.column_stack([traj.value(k)[:7, 0] for k in knots])
    rates = np.column_stack([traj.EvalDerivative(k, 1)[:7, 0] for k in knots])
    rates[:, 0] = rates[:, -1] = 0.0
    return PiecewisePolynomial.CubicHermite(knots, values, rates)


def plan_transfer(scene, q0, q1, fingers: float, min_distance: float = 0.01, safe_height: float = 0.30,
                  yaw0: float | None = None, yaw1: float | None = None,
                  fraction: float = SPEED_FRACTION) -> Plan:
    """A collision-free arm trajectory from q0 to q1 (7 joints each) with the fingers fixed,
    within `fraction` of the joints' velocity and acceleration limits."""
    start = time.perf_counter()
    f = np.array([fingers, fingers])
    close_call = {}
    seed, status = _kto(scene, q0, q1, f, None, fraction=fraction)
    if seed is not None:
        traj, status = _kto(scene, q0, q1, f, min_distance, seed=seed, fraction=fraction)
        if traj is not None:
            arm = _arm_only(traj)
            # A transfer may start or end touching something (an object just released, the
            # held object brushing its neighbour); the optimiser's constraints, like this
            # check, apply strictly inside the path.
            clearance = path_clearance(scene, arm, f, skip_ends=0.08)
            if clearance >= 0.5 * min_distance:
                return Plan(True, arm, "ok", time.perf_counter() - start, "kto", {"clearance": clearance})
            status = f"dense check found clearance {clearance:.4f} m"
            if clearance > 0.0:
                close_call = {"close_call": arm, "close_call_clearance": clearance}
    # Retry through a safe height: up, across, down, each segment checked.
    via = _via_safe_height(scene, q0, q1, f, safe_height, yaw0, yaw1, fraction)
    if via is not None:
        return Plan(True, via, "ok", time.perf_counter() - start, "safe_height", {"kto_status": status})
    # A failed plan keeps the optimiser's path if it touches nothing, though closer than the
    # margin: for a caller with no better choice (the way back to the observation pose).
    return Plan(False, None, f"no collision-free path (trajectory optimisation: {status}; via a safe height of "
                             f"{safe_height} m: infeasible)", time.perf_counter() - start, "none", close_call)


def _via_safe_height(scene, q0, q1, fingers, height, yaw0, yaw1, fraction=SPEED_FRACTION):
    p0 = scene.tcp_pose(np.r_[q0, fingers]).translation()
    p1 = scene.tcp_pose(np.r_[q1, fingers]).translation()
    up0 = _ik_in_scene(scene, (p0[0], p0[1], max(height, p0[2])), yaw0, q0, fingers)
    up1 = _ik_in_scene(scene, (p1[0], p1[1], max(height, p1[2])), yaw1, q1, fingers)
    if not (up0.success and up1.success):
        return None
    waypoints = [q0, up0.q_arm, up1.q_arm, q1]
    segments = [timed_line(a, b, fraction) for a, b in zip(waypoints[:-1], waypoints[1:])]
    traj = concatenate(segments)
    # The vertical legs start and end in contact-free but close poses (grasp, place); accept a
    # small clearance there, and demand a real one in the carry leg.
    if path_clearance(scene, segments[1], fingers) < 0.005:
        return None
    for seg in (segments[0], segments[2]):
        if path_clearance(scene, seg, fingers, samples=20, skip_ends=0.15) < 0.0:
            return None
    return traj


def _ik_in_scene(scene, position, yaw, seed, fingers) -> IkResult:
    if yaw is None:
        R = scene.tcp_pose(np.r_[seed, fingers]).rotation().matrix()
        yaw = tcp_yaw(R)
    return solve_top_down_ik(scene.plant, scene.plant_context, scene.plant_context, scene.panda, position, yaw,
                             q_seed=seed, min_distance=0.005, finger=float(fingers[0]))


def tcp_yaw(R: np.ndarray) -> float:
    """Jaw yaw of a top-down TCP rotation (inverse of ik.top_down_rotation)."""
    return float(np.arctan2(R[1, 0], R[0, 0]))
