"""GRASP and PUSH with the gantry hand (assets/gantry_hand.py), for Q-network training.

The same motions as the Panda's primitives (motion/primitives.py), with the same geometry
(`MotionConfig`), finger pace, descent stop and success signals, but no IK or trajectory
optimisation: the gantry's joints are the TCP's (x, y, z, yaw). Above `safe_height` nothing
can be touched, so the hand is set there directly (a kinematic move of the robot, never of
an object) and only the parts that touch the scene are simulated: the descent, the closing,
the lift and the push stroke. Objects still move only by contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp_rearr.assets.panda import FINGERS_OPEN
from tamp_rearr.config import MotionConfig
from tamp_rearr.motion.primitives import (CLOSE_TIME, CONTROL_DT, FINGER_PUSHBACK_LIMIT, FINGERS_CLOSED,
                                          MIN_GRASP_Z, OPEN_TIME, move_fingers, object_between_fingers,
                                          object_touching_fingers)

FAST = 0.5  # m/s through free space above the approach height
SLOW = 0.15  # m/s for the approach, the lift and the push stroke (the arm's tracking pace)
# The hand is set down (kinematically) this far above everything within HAND_REACH of the
# action's (x, y), where that is below safe_height: the descent from safe_height through
# empty air was a fifth of a training action's simulated time. HAND_REACH: the hand's half
# length (10.4 cm) and a margin; the clearance counts the fingertips 1 cm below the TCP.
HAND_REACH = 0.125  # m
JUMP_CLEARANCE = 0.03  # m


@dataclass
class HandOutcome:
    primitive: str
    executed: bool
    reason: str
    finger_width: float  # after the lift (GRASP) or the stroke (PUSH)
    closed: bool = False  # GRASP: the jaw was closed (not when the descent was stopped)
    held: str | None = None  # simulator truth, for the trainer's bookkeeping
    sim_time: float = 0.0


class HandPrimitives:
    def __init__(self, world, motion: MotionConfig):
        if world.robot_kind != "gantry_hand":
            raise ValueError(f"HandPrimitives needs a gantry-hand world, not {world.robot_kind!r}")
        self.world = world
        self.cfg = motion

    def _jump(self, x, y, z, yaw, finger) -> None:
        """Set the hand at a pose in free space, at rest (nothing held, nothing touched)."""
        self.world.hold_arm(np.array([x, y, z, yaw]), finger)
        self.world.advance(0.02)

    def _jump_above(self, x, y, hover, yaw, finger) -> None:
        """Set the hand above (x, y), at `hover` or higher where something within HAND_REACH
        stands taller, never above safe_height: where the simulated descent starts."""
        clear = self.world.top_near(x, y, HAND_REACH) + JUMP_CLEARANCE
        self._jump(x, y, min(self.cfg.safe_height, max(hover, clear)), yaw, finger)

    def _move(self, target, finger: float, speed: float, stop=None) -> tuple[bool, float]:
        """Straight line of the TCP to `target` (x, y, z; yaw kept) at `speed`, PD-tracked;
        `stop()` halts it where it is. Returns (completed, simulated seconds)."""
        world = self.world
        q0 = world.arm_positions()
        q1 = np.r_[np.asarray(target, float), q0[3]]
        T = max(np.linalg.norm(q1[:3] - q0[:3]) / speed, CONTROL_DT)
        v = (q1 - q0) / T
        t, halted = 0.0, False
        while t < T:
            t = min(T, t + CONTROL_DT)
            world.command(q0 + v * t, v, finger)
            world.advance(CONTROL_DT)
            if stop is not None and stop():
                halted = True
                break
        world.command(world.arm_positions() if halted else q1, np.zeros(4), finger)
        world.advance(0.05)
        return not halted, t + 0.05

    def _landed_on_top(self) -> bool:
        return self.world.finger_pushback() > FINGER_PUSHBACK_LIMIT

    def rest(self) -> None:
        self._jump(*self.world.rest_pose, self.world.finger_width() / 2)

    def grasp(self, x: float, y: float, z: float, theta: float) -> HandOutcome:
        """Approach above, descend (halted if the fingertips land on top), close, lift; the
        outcome's finger width is the paper's grasp signal."""
        c = self.cfg
        z = max(z, MIN_GRASP_Z)
        sim = 0.0
        self._jump_above(x, y, z + c.approach_height, theta, FINGERS_OPEN)
        _, dt = self._move((x, y, z + c.approach_height), FINGERS_OPEN, FAST, stop=self._landed_on_top)
        sim += dt
        reached, dt = self._move((x, y, z), FINGERS_OPEN, SLOW, stop=self._landed_on_top)
        sim += dt
        if not reached:
            _, dt = self._move((x, y, z + c.approach_height), FINGERS_OPEN, SLOW)
            self.rest()
            return HandOutcome("GRASP", True, "the fingertips landed on top of the object: descent stopped",
                               self.world.finger_width(), False, None, sim + dt)
        move_fingers(self.world, FINGERS_CLOSED, CLOSE_TIME)
        _, dt = self._move((x, y, z + c.approach_height), FINGERS_CLOSED, SLOW)
        move_fingers(self.world, FINGERS_CLOSED, 0.2)
        sim += dt + CLOSE_TIME + 0.2
        width = self.world.finger_width()
        held = object_between_fingers(self.world, c.grasp_width_threshold)
        return HandOutcome("GRASP", True, "holding" if held else "closed on nothing", width, True, held, sim)

    def drop_held(self, held: str | None) -> None:
        """Training bookkeeping after a grasp: the held object leaves the scene (as if dropped in
        the bin; the trip there teaches nothing), the jaw opens, the hand goes to rest."""
        if held is not None:
            self.world.park([held])
        if object_touching_fingers(self.world):  # pinched, not held: it drops as the jaw opens in the air
            move_fingers(self.world, FINGERS_OPEN, OPEN_TIME)
            self.rest()
        else:  # nothing in the jaw: opened as the hand is set at rest (no time to simulate)
            self._jump(*self.world.rest_pose, FINGERS_OPEN)

    def push(self, x: float, y: float, theta: float) -> HandOutcome:
        """A straight push of `push_length` from (x, y) along theta with closed fingers at
        `push_height`, the jaw across the push direction (as the Panda's PUSH)."""
        c = self.cfg
        z = c.push_height
        end = (x + c.push_length * np.cos(theta), y + c.push_length * np.sin(theta))
        self._jump_above(x, y, z + c.approach_height, theta, FINGERS_CLOSED)
        sim = 0.0
        reached, dt = self._move((x, y, z), FINGERS_CLOSED, FAST, stop=self._landed_on_top)
        sim += dt
        reason = "pushed"
        if reached:
            _, dt = self._move((end[0], end[1], z), FINGERS_CLOSED, SLOW)
            sim += dt
            _, dt = self._move((end[0], end[1], z + c.approach_height), FINGERS_CLOSED, FAST)
        else:
            reason = "the fingertips landed on top of an object: push stopped"
            _, dt = self._move((x, y, z + c.approach_height), FINGERS_CLOSED, FAST)
        sim += dt
        width = self.world.finger_width()
        self.rest()
        return HandOutcome("PUSH", True, reason, width, False, None, sim)
