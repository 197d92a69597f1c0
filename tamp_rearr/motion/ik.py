"""Inverse kinematics for top-down parallel-jaw poses of the Panda.

The tool-centre point (panda_hand_tcp) is put at a world position with the hand pointing
straight down and the jaw turned by `yaw`, within joint limits and with a minimum distance
between every pair of collision geometries that may collide (the Panda's self-collision
filters apply). Every other body of the plant (free objects) is held where the context has
it. An unreachable pose is a result with `success=False` and a reason, never an exception.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tamp_rearr.assets.panda import ARM_JOINTS, FINGERS_OPEN, Q_READY

# SNOPT major iterations for one IK solve. A solvable top-down pose solves in a few dozen
# (1-120 ms here); one that cannot be solved (past a joint limit, the hand against a neighbour)
# ran to SNOPT's default limit of 1000, 2-6 s each, and a refused grasp costs six solves. At
# 200, on the grasps of a 19-object scene (16-20 selective episode 13: its five refused grasps
# and 15 others), every answer and yaw was the same as without the cap and the 148 solves took
# 35 s instead of 75; at 50, one yaw differed. The agent's first 30 steps of that episode were
# the same with and without the cap.
IK_MAJOR_ITERATIONS = 200


@dataclass(frozen=True)
class IkResult:
    success: bool
    q_arm: np.ndarray | None
    reason: str
    solve_time: float


def top_down_rotation(yaw: float):
    """Hand z axis down, jaw closing direction (hand y) at `yaw` about world z."""
    from pydrake.math import RotationMatrix

    return RotationMatrix.MakeZRotation(yaw) @ RotationMatrix.MakeXRotation(np.pi)


def _normalised_positions(plant, context) -> np.ndarray:
    """Positions with every free body's quaternion renormalised (simulated ones drift off
    unit length, and IK rejects them as invalid input)."""
    q = plant.GetPositions(context).copy()
    for index in plant.GetFloatingBaseBodies():
        body = plant.get_body(index)
        start = body.floating_positions_start()
        quat = q[start:start + 4]
        q[start:start + 4] = quat / np.linalg.norm(quat)
    return q


def solve_top_down_ik(plant, context, scratch_context, robot, position, yaw: float, q_seed=None,
                      min_distance: float = 0.005, position_tolerance: float = 0.001,
                      angle_tolerance: float = 0.02, finger: float = FINGERS_OPEN) -> IkResult:
    """Arm joint angles putting the TCP at `position` pointing down at jaw angle `yaw`.

    `context` holds the scene as it is; `scratch_context` is a plant context inside a diagram
    whose SceneGraph answers distance queries (its positions are overwritten)."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import SnoptSolver, Solve

    start = time.perf_counter()
    q_all = _normalised_positions(plant, context)
    ik_context = scratch_context
    plant.SetPositions(ik_context, q_all)
    ik = InverseKinematics(plant, ik_context, with_joint_limits=True)
    q = ik.q()
    prog = ik.get_mutable_prog()
    arm_idx = np.array([plant.GetJointByName(j, robot).position_start() for j in ARM_JOINTS])
    finger_idx = np.array([plant.GetJointByName(j, robot).position_start()
                           for j in ("panda_finger_joint1", "panda_finger_joint2")])
    fixed = np.setdiff1d(np.arange(plant.num_positions()), arm_idx)
    q_fixed = q_all.copy()
    q_fixed[finger_idx] = finger
    prog.AddBoundingBoxConstraint(q_fixed[fixed], q_fixed[fixed], q[fixed])
    tcp = plant.GetFrameByName("panda_hand_tcp", robot)
    p = np.asarray(position, dtype=float)
    ik.AddPositionConstraint(tcp, np.zeros(3), plant.world_frame(), p - position_tolerance, p + position_tolerance)
    ik.AddOrientationConstraint(plant.world_frame(), top_down_rotation(yaw), tcp, _identity_rotation(),
                                angle_tolerance)
    if min_distance is not None:
        ik.AddMinimumDistanceLowerBoundConstraint(min_distance)
    seed_arm = np.asarray(Q_READY if q_seed is None else q_seed, dtype=float)
    # Stay near the seed: among the many solutions, prefer the one the arm is already close to.
    prog.AddQuadraticErrorCost(0.01 * np.eye(len(arm_idx)), seed_arm, q[arm_idx])
    guess = q_fixed.copy()
    guess[arm_idx] = seed_arm
    prog.SetInitialGuess(q, guess)
    if IK_MAJOR_ITERATIONS is not None:
        prog.SetSolverOption(SnoptSolver.id(), "Major iterations limit", IK_MAJOR_ITERATIONS)
    result = Solve(prog)
    elapsed = time.perf_counter() - start
    if not result.is_success():
        return IkResult(False, None, f"IK infeasible ({result.get_solution_result().name}) for TCP at "
                                     f"{np.round(p, 3).tolist()}, yaw {yaw:.2f} rad", elapsed)
    return IkResult(True, result.GetSolution(q)[arm_idx], "ok", elapsed)


def _identity_rotation():
    from pydrake.math import RotationMatrix

    return RotationMatrix()
