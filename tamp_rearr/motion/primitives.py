"""GRASP, PUSH, PLACE and DISCARD on the simulated Panda.

Each primitive takes world coordinates, plans with the kinematic planning scene (IK,
trajectory optimisation with the held object in the collision checks), executes by joint PD
tracking in the physics simulation (objects move only by contact) and returns a
`MotionOutcome`. An infeasible plan is an outcome with its reason, never an exception;
after any primitive the arm is back at the observation pose, out of the camera's view.

This is the robot driver, so it reads the simulated robot's state (joint angles, finger
width) and, to model what it carries for collision checking, the held object's pose. It
never looks at images: success signals that need the camera are the environment's job.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from tamp_rearr.assets.panda import FINGER_BODIES, FINGERS_OPEN, Q_OBSERVE, Q_READY
from tamp_rearr.config import BIN_WALL, TOPPLE_HEIGHT, MotionConfig, WorldConfig
from tamp_rearr.motion.ik import solve_top_down_ik
from tamp_rearr.motion.planner import (EMPTY_HAND_SPEED_FRACTION, SPEED_FRACTION, Plan, plan_transfer, tcp_yaw,
                                      timed_line, timed_polyline)
from tamp_rearr.motion.planning_scene import build_planning_scene
from tamp_rearr.sim.footprint import convex_hull, narrowest_width

CONTROL_DT = 0.005  # s between PD target updates while tracking a trajectory
# N of upward contact force on the open fingers that stops a grasp descent (they are resting
# on the object instead of straddling it); the hand's own weight on a fingertip is ~7 N.
FINGER_PUSHBACK_LIMIT = 15.0
CLOSE_TIME = 0.6  # s given to the fingers to close
OPEN_TIME = 0.4
FINGER_SPEED = 0.1  # m/s per finger
FINGERS_CLOSED = 0.0
# rad: the most any joint may turn between two waypoints of a straight move (a few cm apart);
# more means IK jumped to another branch of the arm.
MAX_WAYPOINT_JUMP = 0.5
PLACE_NEIGHBOUR_LIFT = 0.02  # m a placement's release point may rise to clear a neighbour
# A placement given slack (a spot set aside or put back, where a centimetre does not matter)
# first moves its release point sideways, along the contact normal, so that the held object
# keeps PLACE_HELD_CLEARANCE from the nearest neighbour, up to this many rounds. A bowl held by
# its rim slid 3.5 cm in the jaw as it was lifted; put back where it was picked up, it came
# 4.7 mm into a pudding box standing at its goal, so putting it back was refused, its goal was
# refused at every turn, no spot was free for it, and it went to the bin (Table 3, 20 objects,
# accessibility graph, episode 9 at 1baf4ae).
PLACE_SLACK_ROUNDS = 3
# m the held object must keep from the neighbours at the release pose (the hand and the
# fingers, whose pose is known, may come to 2 mm into them, as the held object may into the
# table). The held object hangs as it did when the planning scene was built, give or take its
# slipping and turning in the jaw since: planned 1 mm into a foam brick's edge, a rim-held mug
# (slid 3 mm and turned 2 degrees by then) came down on the brick's top, turned 26 degrees in
# the jaw and toppled (Table 3, 10 objects, position graph, episode 15 at e5dee1f).
PLACE_HELD_CLEARANCE = 0.003
# m the held object may come into its neighbours, by the planning scene, at the release pose of
# a placement that may touch them: putting an object back where it stood, the last try before
# a goal object goes to the bin. A bowl held by its rim, put back where it had stood wedged
# between a sugar box and a gelatin box, came 0.1-0.4 mm into one or the other wherever the
# release point moved; every placement was refused, and it went to the bin (Table 3, 20
# objects, position graph, episode 12 at 1baf4ae). Rebuilt at 3e85059 and put back touching,
# it settled where it had stood, the boxes moved 1 mm. Not for a placement anywhere else: a
# foam brick set down 1 mm into a soup can's side (by the planning scene, 0.1 mm) shoved the
# can 1.8 cm aside.
PLACE_TOUCH_ALLOWANCE = 0.0008
# A held object standing taller than this many times its narrowest width is not let go above a
# neighbour it would come down on (the release point rising to clear it): a pudding box standing
# 8.9 cm tall on its 3.6 cm side, set down 2 cm up on a flat screwdriver's shaft, leaned on a
# finger and fell over when the hand left; lying on its face it is wider than the jaw, and it
# was pushed about until the agent gave up on it (Table 3, 20 objects, accessibility graph,
# episode 0, at 534ed6c and at b9beea1).
TIPS_OVER_RATIO = 1.5
# m an object may hang lower in the hand than at its pick-up before the release point rises by
# the whole of it at once (less is left to the descent's centimetre steps).
PLACE_HANG_ALLOWANCE = 0.03
# An object hanging lower than that (pivoted in the jaw about the fingers' line) is set down,
# not dropped: from where its lowest point clears the table the TCP goes on down, slowly, as far
# as the height it was picked up at, and stops where the table (through the object) holds it
# up: once the descent is under way, the TCP came down less than SET_DOWN_STALL in the last
# SET_DOWN_WINDOW s. The object turns back about the fingers as it lands. Let go from the
# clearance height instead, a banana held 51 degrees off its resting pose by one end fell onto
# its back at its goal and no grasp held it after (Table 3, 10 objects, accessibility graph,
# episode 13, restored at its step 121). The fingers' own push-back does not tell: it peaks at
# 40 N as the end lands and the object then turns at 5-8 N.
SET_DOWN_STALL, SET_DOWN_WINDOW, SET_DOWN_UNDER_WAY = 0.001, 0.1, 0.005  # m, s, m
SET_DOWN_FRACTION = 0.1  # of the joints' speed limits: a descent into contact
SWING_WAIT = 0.6  # s a placement waits at most, before letting go, for the held object to come to rest
SWING_SPEED = 0.005  # m/s: the held object's speed below which it is at rest in the jaw
# m: an object no farther than this from both fingers is pinched (the soft pads sink into it a
# little; a finger that only brushes its side leaves the other centimetres away).
PINCH_GAP = 0.002
# m each finger opens beyond the held object to let it go at a placement: at most, and at least
# (the soft pads sink a millimetre into what they hold).
RELEASE_GAP, MIN_RELEASE_GAP = 0.008, 0.002
# m: TCP heights straight above which the way back to the observation pose is planned again
# when it cannot be planned from where the arm is (after the safe height).
OBSERVE_LIFTS = (0.40, 0.50)
# m the closed fingers must clear everything by where an empty hand closes to go back to the
# observation pose (`go_observe`).
CLOSE_BACK_CLEARANCE = 0.003
MIN_GRASP_Z = 0.012  # m: lowest TCP height for a grasp (fingertips 2.5 mm above the table)
PUSH_HAND_CLEARANCE = 0.003  # m between the hand (the fingers apart) and any neighbour along a push
PUSH_SWEEP_HALF_WIDTH = 0.015  # m either side of a push's line that the fingers meet
PUSH_START_OVERLAP = 0.001  # m the closed fingers may reach into an object at the push's start
# The quarters of the bin that drops cycle through (signs along and across its long side), and
# the room kept between a dropped object and the walls.
BIN_SPOTS = ((1, 1), (-1, -1), (1, -1), (-1, 1))
BIN_WALL_MARGIN = 0.015
# Where the held object's lowest point is let go in the bin, best first (m above the bin's
# floor, and above its rim): dropped from the carrying height (its bottom up to 25 cm above
# the floor), an orange bounced out, a mustard bottle toppled over the wall and screwdrivers
# landed on the rim, each lost to the episode. The hand goes down into the bin as far as the
# walls and what already lies there allow.
BIN_RELEASE_ABOVE_FLOOR = 0.04
BIN_RELEASE_ABOVE_RIM = (-0.03, 0.02)
BIN_RELEASE_CLEARANCE = 0.005  # m between the hand (and what it holds) and the bin or its contents


def move_fingers(world, finger: float, duration: float) -> None:
    """Move both fingers to `finger` within `duration` s, at most FINGER_SPEED (the real
    gripper's pace: a step command would slam the jaw shut and fling a light object away),
    the rest of the robot held where it is. Shared by the Panda and the gantry hand."""
    q = world.arm_positions()
    still = np.zeros(len(q))
    start = world.finger_width() / 2
    ramp = min(duration, abs(finger - start) / FINGER_SPEED)
    t = 0.0
    while t < ramp:
        t = min(ramp, t + CONTROL_DT)
        world.command(q, still, start + (finger - start) * t / ramp)
        world.advance(CONTROL_DT)
    world.command(q, still, finger)
    if duration > ramp:
        world.advance(duration - ramp)


def object_between_fingers(world, width_threshold: float) -> str | None:
    """The object the jaw pinches (simulator truth, for bookkeeping and the planning scene's
    held object), if the jaw is held open wider than `width_threshold`: among the objects near
    the TCP, the one touching both fingers. The nearest lifted object, as this once was, named
    a screwdriver lying under the jaw while the jaw held a mug beside it by its rim; every
    placement then planned for a screwdriver hanging 17 cm below the hand, with the real mug
    against the fingers, and failed (Table 3, 20 objects, position graph, episode 2)."""
    if world.finger_width() < width_threshold:
        return None
    return object_touching_fingers(world)


def object_touching_fingers(world) -> str | None:
    """The object nearest the fingers among those near the TCP, if it is within PINCH_GAP of
    them (simulator truth), however wide the jaw."""
    tcp = world.tcp_pose().translation()
    # Within 12 cm: a bowl taken by its rim has its centre 7-8 cm from the jaw.
    near = [n for n in world.in_scene() if np.linalg.norm(world.pose(n).translation()[:2] - tcp[:2]) < 0.12]
    gaps = {n: world.finger_gap(n) for n in near}
    best = min(gaps, key=gaps.get, default=None)
    return best if best is not None and gaps[best] < PINCH_GAP else None


@dataclass
class MotionOutcome:
    primitive: str
    executed: bool  # the arm moved (False: planning failed, nothing happened)
    reason: str
    finger_width: float
    plan_times: list = field(default_factory=list)  # [kind, seconds] per solve: kind "ik" or "trajopt"
    sim_time: float = 0.0  # simulated seconds spent
    held: str | None = None  # name of the object in the hand afterwards (simulator truth)
    trajectories: list = field(default_factory=list)  # executed arm trajectories, for replay
    grasp_yaw: float | None = None  # GRASP: the jaw yaw used (theta or theta + pi)
    # GRASP refused because objects rest on the one it would lift: where they are, (x, y) of
    # each one's outline centre, so the policy can take them off first.
    rests_on_it: list = field(default_factory=list)
    # GRASP refused for want of clearance: (x, y) of the outline centre of each object that the
    # hand or fingers would meet at the refused poses, nearest first, so the policy can ask
    # that one (not merely the nearest) to make room.
    in_the_way: list = field(default_factory=list)


def tips_over(model) -> bool:
    """Whether the object, standing as it is set down (upright in its model frame, as every goal
    is), is taller than TIPS_OVER_RATIO times its narrowest width. From the model, not from how
    it hangs in the jaw: a flat screwdriver pivoted in the jaw hangs 15 cm tall, and its
    placement beside a plum was refused (Table 3, 20 objects, position graph, episode 0 at
    1f7c7ea)."""
    return model.height > TIPS_OVER_RATIO * narrowest_width(np.asarray(model.footprint))


class PandaPrimitives:
    def __init__(self, world, models: dict, world_config: WorldConfig, motion: MotionConfig):
        self.world = world
        self.models = models
        self.wcfg = world_config
        self.cfg = motion
        self.held: str | None = None
        self.discards = 0  # objects dropped into the bin so far (each goes to the next quarter)
        self.grasp_tcp_height: float | None = None  # TCP height above the table at pick-up
        # Poses that planning queries assume instead of the simulated ones (None: the object is
        # gone), for the oracle's look-ahead; empty outside `assuming`. Nothing moves.
        self._assumed: dict = {}
        # Within `assuming`, planning scenes by what is in them: the questions it asks (several
        # grasps of one object) share scenes, and building one costs a quarter of a second.
        self._scene_cache: dict | None = None
        self._bare = None  # the planning scene without objects, built when first asked for

    @contextmanager
    def assuming(self, poses: dict):
        """Plan as if the named objects stood at the given RigidTransforms (None: absent)."""
        saved, cache = self._assumed, self._scene_cache
        self._assumed = {**saved, **poses}
        self._scene_cache = {}
        try:
            yield self
        finally:
            self._assumed, self._scene_cache = saved, cache

    def _pose_of(self, name: str):
        return self._assumed[name] if name in self._assumed else self.world.pose(name)

    def _present(self) -> list[str]:
        return [n for n in self.world.in_scene() if not (n in self._assumed and self._assumed[n] is None)]

    # -- helpers -----------------------------------------------------------------------------
    def _scene(self, exclude=(), with_held=True):
        world = self.world
        obstacles = [(self.models[n], self._pose_of(n)) for n in self._present()
                     if n not in exclude and n != self.held]
        held = None
        if with_held and self.held is not None:
            held = (self.models[self.held], world.hand_pose().inverse() @ world.pose(self.held))
        if self._scene_cache is None:
            return build_planning_scene(self.wcfg, obstacles, held)
        key = tuple((m.name, X.GetAsMatrix34().tobytes()) for m, X in obstacles + ([held] if held else []))
        if key not in self._scene_cache:
            self._scene_cache[key] = build_planning_scene(self.wcfg, obstacles, held)
        return self._scene_cache[key]

    def _bare_scene(self):
        """The planning scene with no objects in it (the table and the bin only)."""
        if self._bare is None:
            self._bare = build_planning_scene(self.wcfg, [], None)
        return self._bare

    def _ik(self, scene, position, yaw, seed, min_distance, finger, outcome, seed_only: bool = False):
        """IK from the given seed, then (unless `seed_only`) from the ready pose turned towards
        the target (IK is local: a far seed can miss a solution that exists)."""
        turned = np.array(Q_READY)
        turned[0] = np.arctan2(position[1], position[0])
        result = None
        for q_seed in (seed,) if seed_only else (seed, turned, Q_READY):
            result = solve_top_down_ik(scene.plant, scene.plant_context, scene.plant_context, scene.panda, position,
                                       yaw, q_seed=q_seed, min_distance=min_distance, finger=finger)
            outcome.plan_times.append(["ik", result.solve_time])
            if result.success:
                break
        return result

    def _follow(self, trajectory, finger: float, outcome: MotionOutcome, stop=None) -> bool:
        """Track a trajectory; `stop()` (checked every control step) halts the arm where it is.
        Returns False if it was halted."""
        world = self.world
        start = world.context.get_time()
        T = trajectory.end_time()
        t = 0.0
        halted = False
        while t < T:
            t = min(T, t + CONTROL_DT)
            world.command(trajectory.value(t)[:, 0], trajectory.EvalDerivative(t, 1)[:, 0], finger)
            world.advance(CONTROL_DT)
            if stop is not None and stop():
                halted = True
                break
        end = world.arm_positions() if halted else trajectory.value(T)[:, 0]
        world.command(end, np.zeros(7), finger)
        world.advance(0.1)
        outcome.trajectories.append(trajectory)
        outcome.sim_time += world.context.get_time() - start
        return not halted

    def _fingers(self, finger: float, duration: float, outcome: MotionOutcome) -> None:
        move_fingers(self.world, finger, duration)
        outcome.sim_time += duration

    def _transfer(self, scene, q_goal, finger, outcome, yaw_goal=None) -> Plan:
        q0 = self.world.arm_positions()
        plan = plan_transfer(scene, q0, q_goal, self._planned_fingers(finger), self.cfg.min_distance,
                             self.cfg.safe_height, yaw1=yaw_goal, fraction=self._speed_fraction())
        outcome.plan_times.append(["trajopt", plan.solve_time])
        if plan.success:
            self._follow(plan.trajectory, finger, outcome)
        return plan

    def _planned_fingers(self, finger: float) -> float:
        """The finger joint value a motion is planned with when commanded `finger`: holding
        something, where the fingers stand, on the held object's sides (the command keeps
        squeezing, FINGERS_CLOSED). Planned closed, a carry with a lemon in the jaw swept a finger,
        2.7 cm out from the TCP, into a standing mustard bottle's shoulder and toppled it onto a
        goal spot (Table 3, 10 objects, graph unsequenced, episode 0 at 835c076)."""
        return self.world.finger_width() / 2 if self.held is not None else finger

    def _speed_fraction(self) -> float:
        """Of the joints' limits, for a transfer: slower with something in the hand."""
        return SPEED_FRACTION if self.held is not None else EMPTY_HAND_SPEED_FRACTION

    def _line(self, q_goal, finger, outcome) -> None:
        self._follow(timed_line(self.world.arm_positions(), q_goal), finger, outcome)

    def _straight(self, scene, start, end, yaw, seed, finger, outcome, pieces: int = 4):
        """Joint waypoints along the Cartesian segment start -> end (TCP pointing down at yaw).
        A single joint-space line between the end poses bows away from the straight line by
        a centimetre or more, enough to knock the object being approached. None if a
        waypoint is unreachable."""
        qs = []
        for s in np.linspace(0.0, 1.0, pieces + 1)[1:]:
            p = (1 - s) * np.asarray(start) + s * np.asarray(end)
            # Each waypoint from the one before, and near it: a solution on another IK branch
            # (the elbow flipped) is as good a pose, but the joint-space move between the two
            # swings the hand centimetres off the line (a grasp descent near the robot's base
            # landed a finger on a cup 2.8 cm beside its target and knocked it away).
            for seed_only in (True, False):
                r = self._ik(scene, p, yaw, seed, None, finger, outcome, seed_only=seed_only)
                if r.success and np.max(np.abs(r.q_arm - seed)) <= MAX_WAYPOINT_JUMP:
                    break
            else:
                return None
            qs.append(r.q_arm)
            seed = r.q_arm
        return qs

    def _follow_waypoints(self, qs, finger, outcome, fraction: float = 0.5, stop=None) -> bool:
        return self._follow(timed_polyline([self.world.arm_positions()] + list(qs), fraction), finger, outcome, stop)

    @staticmethod
    def _bodies_but_fingers(scene) -> list[str]:
        names = [scene.plant.get_body(i).name() for i in scene.plant.GetBodyIndices(scene.panda)]
        return [n for n in names if n not in FINGER_BODIES]

    def _landed_on_top(self) -> bool:
        """The open fingertips press down on something (the jaw is not around the object)."""
        return self.world.finger_pushback() > FINGER_PUSHBACK_LIMIT

    def _current_finger_target(self) -> float:
        return FINGERS_CLOSED if self.held is not None else FINGERS_OPEN

    def go_observe(self, outcome: MotionOutcome) -> None:
        """Back to the observation pose (out of the camera's view), collision-free."""
        finger = self._current_finger_target()
        scene = self._scene()
        plan = self._transfer(scene, Q_OBSERVE, finger, outcome)
        if plan.success:
            return
        # An empty hand may go back closed, 8 cm narrower across the jaw, and is planned again
        # so before anything else: with no path for the open fingers from beside a lemon just
        # placed near the robot's base, the arm took the optimiser's path 2.2 mm from a
        # standing mustard bottle, a finger touched it on the way (Table 3, 10 objects,
        # unsequenced, episode 0, rebuilt at e96082d), and in the rebuild it fell. The jaw closes
        # where it is (risen 12 cm from what it let go, or where it closed on nothing) only where
        # the planning scene shows the closed fingers clear of everything: a tall object let go
        # low may still stand between them. Should it close on something after all, it opens
        # again and goes on open.
        q_closed = np.r_[self.world.arm_positions(), FINGERS_CLOSED, FINGERS_CLOSED]
        if self.held is None and finger != FINGERS_CLOSED and scene.finger_clearance(q_closed) > CLOSE_BACK_CLEARANCE:
            self._fingers(FINGERS_CLOSED, CLOSE_TIME, outcome)
            if self.world.finger_width() < self.cfg.grasp_width_threshold:
                finger = FINGERS_CLOSED
                plan = self._transfer(scene, Q_OBSERVE, finger, outcome)
                if plan.success:
                    return
            else:
                self._fingers(finger, OPEN_TIME, outcome)
        # No path with the full margin from here: plan again from higher up, straight above
        # (the arm has more room there), in OBSERVE_LIFTS. The first path with the full
        # margin wins; else the one that clears everything by the most, though by less (a
        # joint-space line back from a placement swept a standing mustard bottle over, and so
        # did the one after the lift to the safe height, from beside a bottle just placed:
        # Table 3, 10 objects, position graph, episode 0).
        q = self.world.arm_positions()
        planned = self._planned_fingers(finger)
        X = scene.tcp_pose(np.r_[q, planned, planned])
        p, yaw = X.translation(), tcp_yaw(X.rotation().matrix())
        best = (plan.details.get("close_call_clearance", -np.inf), [], plan.details.get("close_call"))
        for height in (self.cfg.safe_height, *OBSERVE_LIFTS):
            if height <= p[2] + 0.01:
                continue
            up = self._straight(scene, p, (p[0], p[1], height), yaw, q, planned, outcome)
            if up is None:
                break
            lifted = plan_transfer(scene, up[-1], Q_OBSERVE, planned, self.cfg.min_distance, self.cfg.safe_height,
                                   fraction=self._speed_fraction())
            outcome.plan_times.append(["trajopt", lifted.solve_time])
            if lifted.success:
                best = (np.inf, up, lifted.trajectory)
                break
            if lifted.details.get("close_call_clearance", -np.inf) > best[0]:
                best = (lifted.details["close_call_clearance"], up, lifted.details["close_call"])
        _, up, path = best
        if path is not None:
            if up:
                self._follow_waypoints(up, finger, outcome)
            self._follow(path, finger, outcome)
            return
        # Last resort: straight up to the safe height first, then a joint-space line.
        up = self._straight(scene, p, (p[0], p[1], max(p[2], self.cfg.safe_height)), yaw, q, planned, outcome)
        if up is not None:
            self._follow_waypoints(up, finger, outcome)
        self._line(Q_OBSERVE, finger, outcome)

    def _finish(self, outcome: MotionOutcome) -> MotionOutcome:
        outcome.finger_width = self.world.finger_width()
        outcome.held = self.held
        return outcome

    def _object_at(self, x: float, y: float, z: float | None = None) -> str | None:
        """The object whose outline seen from above holds (x, y), the topmost if several
        (simulator truth: to leave the grasped object out of the hand's clearance check, and
        for the support check). With `z` (a grasp's TCP height): the topmost of those whose
        height range holds z, the one the jaw would close on, if there is one. The outline is
        the footprint prism in its full pose, so a toppled object's outline is right too."""
        best, top, at_z = None, -1.0, None
        for name in self._present():
            corners = self._prism_corners(name)
            low, high = float(corners[:, 2].min()), float(corners[:, 2].max())
            if not _contains(convex_hull(corners[:, :2]), x, y):
                continue
            if high > top:
                best, top = name, high
            if z is not None and low <= z <= high and (at_z is None or high > at_z[1]):
                at_z = (name, high)
        return at_z[0] if at_z is not None else best

    def _refused_for(self, on_top: list, below: str, doing: str, out: MotionOutcome) -> MotionOutcome:
        """`out` refused, with nothing moved, because `on_top` rest on `below`: the reason, and
        where each of them is (`rests_on_it`, its outline's centre) for the policy to take off first."""
        one = len(on_top) == 1
        out.reason = f"{', '.join(on_top)} {'rests' if one else 'rest'} on {below}: {doing} it would drop " \
                     f"{'it' if one else 'them'}"
        out.rests_on_it = [tuple(float(v) for v in self._outline_centre(n)) for n in on_top]
        return self._finish(out)

    def _outline_centre(self, name: str) -> np.ndarray:
        """(x, y) of the centre of the object's outline seen from above."""
        return self._outline(name)[0].mean(axis=0)

    def _objects_along(self, start, end, half_width: float) -> list[str]:
        """The objects whose outline comes within `half_width` of the segment start -> end
        (extended by a push's travel beyond it): what a push meets on its way."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        d = (end - start) / max(np.linalg.norm(end - start), 1e-9)
        n = np.array([-d[1], d[0]])
        points = [start + s * d + w * n for s in np.arange(0.0, np.linalg.norm(end - start) + 0.03, 0.005)
                  for w in (-half_width, 0.0, half_width)]
        met = []
        for name in self._present():
            outline, _ = self._outline(name)
            if any(_contains(outline, *p) for p in points):
                met.append(name)
        return met

    def _pushed_along(self, start, end) -> list[str]:
        """What a push's hand-clearance check leaves out, as the fingers' to touch: the objects
        on the stroke's line, and the low ones within PUSH_SWEEP_HALF_WIDTH of it. An object
        taller than TOPPLE_HEIGHT that the stroke only grazes stays in the check: left out, a
        standing mustard bottle 1.2 cm beside the line was swept over by the hand's body
        (16-20 selective episode 3)."""
        on_line = set(self._objects_along(start, end, 0.0))
        return [n for n in self._objects_along(start, end, PUSH_SWEEP_HALF_WIDTH)
                if n in on_line or self._outline(n)[1] <= TOPPLE_HEIGHT]

    def _outline(self, name: str) -> tuple[np.ndarray, float]:
        """The object's outline seen from above (its footprint prism in its full pose) and
        the height of the prism's top corner."""
        world = self._prism_corners(name)
        return convex_hull(world[:, :2]), float(world[:, 2].max())

    def _prism_corners(self, name: str) -> np.ndarray:
        """World corners of the object's footprint prism (its collision outline extruded over
        its height) in its full pose."""
        m = self.models[name]
        fp = np.asarray(m.footprint)
        corners = np.vstack([np.c_[fp, np.full(len(fp), z)] for z in (m.bottom_z, m.bottom_z + m.height)])
        X = self._pose_of(name)
        return corners @ X.rotation().matrix().T + X.translation()

    def _which_is_held(self) -> str | None:
        return object_between_fingers(self.world, self.cfg.grasp_width_threshold)

    # -- grasp yaw ---------------------------------------------------------------------------
    def choose_grasp_yaw(self, x, y, z, theta, then=None, quick: bool = False,
                         met: list | None = None) -> tuple[float | None, str]:
        """theta or theta + pi (the same parallel-jaw grasp), whichever keeps both the grasp and
        what follows reachable. `then`: None, ("bin",) or ("place", x, y, yaw) where yaw is the
        hand yaw at release for grasp yaw `theta`. `quick`: the pre-grasp and grasp poses
        only, not the straight descent between them (a look-ahead's question). `met`, if
        given, is extended with the objects that a pre-grasp or grasp pose refused for want
        of clearance would meet (where the same pose among no objects can be reached)."""
        scene = self._scene()
        # The fingers may touch the object they grasp, but the hand must clear its neighbours.
        around = self._scene(exclude=[self._object_at(x, y)])
        dummy = MotionOutcome("choose", False, "", 0.0)
        reasons = []

        def against_neighbours(among, position, yaw, seed, clearance) -> bool:
            """A pose refused in `among`: is it reachable among no objects, and if so what
            would the robot meet there (added to `met`)?"""
            bare = self._ik(self._bare_scene(), position, yaw, seed, clearance, FINGERS_OPEN, dummy)
            if bare.success and met is not None:
                q = np.r_[bare.q_arm, FINGERS_OPEN, FINGERS_OPEN]
                met.extend(n for n in among.obstacles_met(q, clearance) if n not in met)
            return bare.success

        for yaw in (theta, theta + np.pi):
            yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
            above = (x, y, z + self.cfg.approach_height)
            pre = self._ik(scene, above, yaw, Q_READY, 0.005, FINGERS_OPEN, dummy)
            if not pre.success:
                if met is not None:
                    against_neighbours(scene, above, yaw, Q_READY, 0.005)
                reasons.append(f"yaw {yaw:.2f}: pre-grasp unreachable")
                continue
            grasp = self._ik(around, (x, y, z), yaw, pre.q_arm, 0.002, FINGERS_OPEN, dummy)
            if not grasp.success:
                # Which of the two, for whoever reads the log: the same IK among no objects.
                reasons.append(f"yaw {yaw:.2f}: grasp pose " + (
                    "against a neighbour" if against_neighbours(around, (x, y, z), yaw, pre.q_arm, 0.002)
                    else "beyond the joint limits or against the table"))
                continue
            if not quick and self._straight(scene, above, (x, y, z), yaw, pre.q_arm, FINGERS_OPEN, dummy) is None:
                reasons.append(f"yaw {yaw:.2f}: no straight descent (the arm would change its IK branch)")
                continue
            if then is not None and then[0] == "place":
                _, px, py, pyaw = then
                pyaw = pyaw + (yaw - theta)
                place = self._ik(scene, (px, py, z + self.cfg.approach_height), pyaw, Q_READY, None,
                                 FINGERS_CLOSED, dummy)
                if not place.success:
                    reasons.append(f"yaw {yaw:.2f}: the placement that follows is beyond the joint limits")
                    continue
            return yaw, "ok"
        return None, "; ".join(reasons) or "no yaw"

    # -- primitives --------------------------------------------------------------------------
    def grasp(self, x: float, y: float, z: float, theta: float, then=None, disturb: bool = False) -> MotionOutcome:
        """Approach above, descend, close, lift; the jaw closes along the hand's y axis, at yaw
        theta (or theta + pi, see choose_grasp_yaw). Refused, with nothing moved, when other
        objects rest on the one it would lift, unless `disturb`: they are to be taken off first."""
        out = MotionOutcome("GRASP", False, "", self.world.finger_width())
        if self.held is not None:
            out.reason = "already holding an object"
            return self._finish(out)
        z = max(z, MIN_GRASP_Z)
        target = self._object_at(x, y, z)
        on_top = [] if disturb or target is None else self.world.resting_on(target)
        if on_top:
            return self._refused_for(on_top, target, "lifting", out)
        met = []
        yaw, why = self.choose_grasp_yaw(x, y, z, theta, then, met=met)
        if yaw is None:
            out.reason = f"no reachable grasp: {why}"
            out.in_the_way = [tuple(float(v) for v in self._outline_centre(n)) for n in met if n != target]
            return self._finish(out)
        scene = self._scene()
        above = (x, y, z + self.cfg.approach_height)
        pre = self._ik(scene, above, yaw, Q_READY, 0.005, FINGERS_OPEN, out)
        down = self._straight(scene, above, (x, y, z), yaw, pre.q_arm, FINGERS_OPEN, out) if pre.success else None
        if down is None:
            out.reason = "no straight descent to the grasp within the joint limits (on one IK branch)"
            return self._finish(out)
        up = self._straight(scene, (x, y, z), above, yaw, down[-1], FINGERS_CLOSED, out)
        self._fingers(FINGERS_OPEN, 0.05, out)
        plan = self._transfer(scene, pre.q_arm, FINGERS_OPEN, out, yaw)
        if not plan.success:
            out.reason = plan.reason
            return self._finish(out)
        out.executed = True
        if not self._follow_waypoints(down, FINGERS_OPEN, out, fraction=0.3, stop=self._landed_on_top):
            # A real arm's collision reflex: back off rather than press the object into the table.
            self._follow_waypoints(up or [pre.q_arm], FINGERS_OPEN, out, fraction=0.3)
            out.reason = "the fingertips landed on top of the object: descent stopped"
            out.grasp_yaw = yaw
            self.go_observe(out)
            return self._finish(out)
        self._fingers(FINGERS_CLOSED, CLOSE_TIME, out)
        self._follow_waypoints(up or [pre.q_arm], FINGERS_CLOSED, out, fraction=0.3)
        self._fingers(FINGERS_CLOSED, 0.2, out)
        self.held = self._which_is_held()
        out.grasp_yaw = yaw
        if self.held is not None:
            self.grasp_tcp_height = z
            out.reason = "holding"
        else:
            out.reason = "closed on nothing"
            self._fingers(FINGERS_OPEN, OPEN_TIME, out)
            self.go_observe(out)
        return self._finish(out)

    def _still_holding(self, out: MotionOutcome) -> bool:
        if self.held is not None and self._which_is_held() is None:
            out.reason = f"dropped {self.held} while carrying"
            self.held = None
            self._fingers(FINGERS_OPEN, 0.1, out)
        return self.held is not None

    def place(self, x: float, y: float, yaw: float, slack: float = 0.0, touching: bool = False) -> MotionOutcome:
        """Carry the held object so the TCP comes down at (x, y) with jaw yaw `yaw` (the TCP's
        own yaw, as `grasp_yaw` of the grasp outcome is), release just above the table (an
        object pivoted in the jaw is set down on it first), retreat. `slack`: m the release
        point may move sideways to keep the held object clear of a neighbour (`_nudged`).
        `touching`: the held object may come PLACE_TOUCH_ALLOWANCE into its neighbours at the
        release pose, rather than keep PLACE_HELD_CLEARANCE from them."""
        out = MotionOutcome("PLACE", False, "", self.world.finger_width())
        if not self._still_holding(out):
            out.reason = out.reason or "nothing held"
            return self._finish(out)
        yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
        z = self.grasp_tcp_height + self.cfg.release_height
        scene = self._scene()
        # The fingers as they are, around the held object, for the clearance checks (closed to
        # nothing, they passed a place with a cup 3 cm from the TCP, and the fingers holding a
        # 5 cm brick were against it); the commands keep squeezing (FINGERS_CLOSED).
        grip = self.world.finger_width() / 2
        nudged = self._nudged(scene, x, y, z, yaw, grip, slack, out) if slack > 0.0 else (x, y)
        moved = float(np.hypot(nudged[0] - x, nudged[1] - y))
        x, y = nudged
        above = (x, y, z + self.cfg.approach_height)
        pre = self._ik(scene, above, yaw, self.world.arm_positions(), 0.005, grip, out)
        if not pre.success:
            out.reason = self._place_refusal(scene, above, yaw, grip, out, f"place unreachable: {pre.reason}")
            return self._finish(out)
        # An object that hangs far below where it was held at the pick-up (a screwdriver held
        # off its handle's weight pivots 50 degrees in the jaw, its tip 13 cm below the TCP) is
        # let go that much higher, from where its lowest point just clears the table: the
        # descent below could not absorb it, and every placement, a buffer spot and putting it
        # back alike, failed to plan; the screwdriver, a target, went to the bin (Table 3, 10
        # objects, episode 2, replayed at fd9b067).
        hang = self.cfg.approach_height + self.cfg.release_height - scene.table_clearance(
            np.r_[pre.q_arm, grip, grip])
        set_down = hang > PLACE_HANG_ALLOWANCE
        if set_down:
            z += hang
            above = (x, y, z + self.cfg.approach_height)
            pre = self._ik(scene, above, yaw, self.world.arm_positions(), 0.005, grip, out)
            if not pre.success:
                out.reason = self._place_refusal(
                    scene, above, yaw, grip, out, f"place unreachable for the object hanging {hang * 100:.0f} cm low: "
                                                  f"{pre.reason}")
                return self._finish(out)
        # If the object has turned in the hand (a thin cylinder pivots), it reaches lower than at
        # the pick-up: stop the descent where the held object (in the planning scene, as it
        # hangs now) still clears the table, rather than press it into the table.
        # A neighbour against the hand or the fingers is another matter: lifting the release
        # point above it dropped a tall bottle from 10 cm, and it fell over. A centimetre or two
        # is let pass; beyond that the place fails to plan (the agent tries it turned). The held
        # object itself must be clear of the neighbours before any rise: lifted clear, it comes
        # down that much onto or against them. A rim-held bowl placed at its goal 1.1 cm into a
        # lemon beside it rose 2 cm to clear it (-11, -3, +6 mm at 0, 1, 2 cm up) and came down
        # with its rim on the lemon, which no grasp could then take from under it (Table 3, 20
        # objects, graph none, episode 12 at 1baf4ae, where the lemon was given up; the position
        # graph's, rebuilt from step 116 at 5b6e81b).
        down, cleared = None, False
        held_floor = -PLACE_TOUCH_ALLOWANCE if touching else 0.0  # deeper into a neighbour: it comes down on it
        for lift in np.arange(0.0, self.cfg.approach_height, 0.01):
            down = self._straight(scene, above, (x, y, z + lift), yaw, pre.q_arm, grip, out)
            if down is None:
                break
            everything, neighbours, held = scene.release_clearances(np.r_[down[-1], grip, grip])
            held_clear = held > (held_floor if touching else PLACE_HELD_CLEARANCE)
            if lift == 0.0 and not held_clear:
                if held >= held_floor:
                    how = "the held object would come down against it"
                elif tips_over(self.models[self.held]):
                    how = "the held object, standing tall, would come down on it"
                else:
                    how = "the held object would come down on it"
                out.reason = f"a neighbour is in the way of the place ({how})"
                return self._finish(out)
            if held_clear and everything > -0.002:
                z, cleared = z + lift, True
                break
            if lift >= PLACE_NEIGHBOUR_LIFT and (not held_clear or neighbours < -0.002):
                break
        if down is None:
            out.reason = "place pose beyond the joint limits"
            return self._finish(out)
        if not cleared:
            out.reason = "a neighbour is in the way of the place (the hand or the held object would hit it)"
            return self._finish(out)
        # The jaw lets go by opening only as far as the neighbours leave room (RELEASE_GAP at
        # most, MIN_RELEASE_GAP at least): opened to 8 cm the fingers shoved a cup standing 7 cm
        # from the TCP, along the jaw, 2 cm aside, and a cup standing beside a goal toppled
        # that way (Table 3, 10 objects, position graph, episode 0).
        room = scene.finger_clearance(np.r_[down[-1], grip, grip]) - 0.001
        opening = min(FINGERS_OPEN, grip + float(np.clip(room, MIN_RELEASE_GAP, RELEASE_GAP)))
        up = self._straight(scene, (x, y, z), above, yaw, down[-1], opening, out) or [pre.q_arm]
        plan = self._transfer(scene, pre.q_arm, FINGERS_CLOSED, out, yaw)
        if not plan.success:
            out.reason = plan.reason
            return self._finish(out)
        out.executed = True
        self._follow_waypoints(down, FINGERS_CLOSED, out, fraction=0.3)
        self._let_swing_die(out)
        if set_down:
            self._set_down((x, y, z), self.grasp_tcp_height + self.cfg.release_height, yaw, down[-1], scene, grip, out)
        self._release(out, finger=opening)
        self._follow_waypoints(up, opening, out, fraction=0.3)
        self.go_observe(out)
        out.reason = "released" + (f" ({moved * 100:.1f} cm aside, clear of a neighbour)" if moved > 0.0 else "")
        return self._finish(out)

    def _nudged(self, scene, x: float, y: float, z: float, yaw: float, grip: float, slack: float,
                out: MotionOutcome) -> tuple[float, float]:
        """The release point (x, y) moved sideways, `slack` (m) at most, so that the held object,
        with the TCP at height z, keeps PLACE_HELD_CLEARANCE from every neighbour: each round
        moves it along the normal of the nearest contact by what that contact lacks. (x, y)
        itself where it is clear already, or where that does not clear it (a contact from
        above or below, a move beyond `slack`, one that cannot be reached)."""
        # Each round aims a millimetre beyond the clearance, and a point that keeps half of that
        # millimetre will do: the arm's pose does not follow the release point exactly (a brick
        # moved 6.9 mm to clear a can it came 2.9 mm into stood 1.9 mm, not 4 mm, from it, and
        # after three rounds 3.95 mm, which once counted as not clear).
        want = PLACE_HELD_CLEARANCE + 0.001
        nx, ny, seed = x, y, self.world.arm_positions()
        for round_ in range(PLACE_SLACK_ROUNDS + 1):
            release = self._ik(scene, (nx, ny, z), yaw, seed, None, grip, out)
            if not release.success:
                return x, y
            seed = release.q_arm
            contact = scene.nearest_held_contact(np.r_[release.q_arm, grip, grip], want)
            if contact is None or contact[0] >= PLACE_HELD_CLEARANCE + 0.0005:
                return nx, ny
            if round_ == PLACE_SLACK_ROUNDS:
                break
            distance, normal = contact
            sideways = float(np.hypot(normal[0], normal[1]))
            if sideways < 0.5:
                break  # met from above or below: moving aside does not clear it
            step = (want - distance) / sideways
            nx, ny = nx + normal[0] / sideways * step, ny + normal[1] / sideways * step
            if np.hypot(nx - x, ny - y) > slack:
                break
        return x, y

    def _set_down(self, start, floor: float, yaw: float, seed, scene, grip: float, out: MotionOutcome) -> None:
        """Lower the TCP from `start` straight down to the height `floor`, stopping where it
        stalls (SET_DOWN_STALL); a descent that cannot be planned is left out (the object is let
        go from `start`, as before)."""
        x, y, z = start
        if z - floor < SET_DOWN_UNDER_WAY:  # no way to go
            return
        path = self._straight(scene, start, (x, y, floor), yaw, seed, grip, out)
        if path is None:
            return
        trajectory = timed_polyline([self.world.arm_positions()] + list(path), SET_DOWN_FRACTION)
        t0, track = self.world.context.get_time(), []

        def stalled() -> bool:
            t, h = self.world.context.get_time(), float(self.world.tcp_pose().translation()[2])
            track.append((t, h))
            while len(track) > 1 and track[1][0] <= t - SET_DOWN_WINDOW + 1e-9:
                track.pop(0)
            # Not while the move eases in from rest: once it is on its way down (a fifth of its
            # time gone, or SET_DOWN_UNDER_WAY come down, whichever is first).
            under_way = z - h > SET_DOWN_UNDER_WAY or t - t0 > 0.2 * trajectory.end_time()
            return under_way and t - track[0][0] >= SET_DOWN_WINDOW - 1e-9 and track[0][1] - h < SET_DOWN_STALL

        self._follow(trajectory, FINGERS_CLOSED, out, stop=stalled)
        self._let_swing_die(out)

    def _place_refusal(self, scene, above, yaw, grip, out, unreachable: str) -> str:
        """Why no pre-place pose was found: a neighbour, if the pose is reachable without the
        clearance margin (the policy then asks for room), else `unreachable`. A lemon's goal
        6.6 cm from a standing mustard bottle was refused as "IK infeasible" six times over,
        so the bottle was never asked to make room (Table 3, 10 objects, no graph, episode 0
        at e3eeb47)."""
        if self._ik(scene, above, yaw, self.world.arm_positions(), None, grip, out).success:
            return "a neighbour is in the way of the place (no pose above it clears the neighbours)"
        return unreachable

    def discard(self) -> MotionOutcome:
        """Carry the held object above the bin and let go."""
        out = MotionOutcome("DISCARD", False, "", self.world.finger_width())
        if not self._still_holding(out):
            out.reason = out.reason or "nothing held"
            return self._finish(out)
        h = self.wcfg.bin_size[2]
        scene = self._scene()
        target = None
        spots = self._bin_spots()
        for (x, y), yaw in ((spot, yaw) for spot in spots for yaw in self._bin_yaws()):
            target = self._ik(scene, (x, y, max(self.cfg.safe_height, h + 0.2)), yaw, self.world.arm_positions(),
                              0.005, self._planned_fingers(FINGERS_CLOSED), out)
            if target.success:
                break
        if not target.success:
            out.reason = f"bin unreachable: {target.reason}"
            return self._finish(out)
        plan = self._transfer(scene, target.q_arm, FINGERS_CLOSED, out)
        if not plan.success:
            out.reason = plan.reason
            return self._finish(out)
        out.executed = True
        self.discards += 1
        up = self._lower_into_bin(out)
        self._release(out, extra=0.4)
        if up is not None:
            self._follow_waypoints(up, FINGERS_OPEN, out)
        self.go_observe(out)
        out.reason = "dropped into the bin"
        return self._finish(out)

    def _lower_into_bin(self, out: MotionOutcome):
        """From above the bin, straight down until the held object's lowest point is a few
        centimetres above the floor (or, where the walls or the bin's contents stop the hand,
        just below or above the rim). Returns the way back up (None: it stayed where it was)."""
        floor = BIN_WALL  # the floor's top
        rim = self.wcfg.bin_size[2]
        q0 = self.world.arm_positions()
        scene = self._scene()
        grip = self._planned_fingers(FINGERS_CLOSED)
        X = scene.tcp_pose(np.r_[q0, grip, grip])
        start, yaw = X.translation(), tcp_yaw(X.rotation().matrix())
        bottom = self._lowest_point(self.held)
        for release in (floor + BIN_RELEASE_ABOVE_FLOOR, *(rim + d for d in BIN_RELEASE_ABOVE_RIM)):
            drop = bottom - release
            if drop <= 0.01:
                break  # already that low
            end = (start[0], start[1], start[2] - drop)
            down = self._straight(scene, start, end, yaw, q0, grip, out)
            if down is None or scene.min_distance(np.r_[down[-1], grip, grip]) < BIN_RELEASE_CLEARANCE:
                continue
            self._follow_waypoints(down, FINGERS_CLOSED, out, fraction=0.3)
            self._let_swing_die(out)
            back = self._straight(scene, end, start, yaw, down[-1], FINGERS_OPEN, out)
            return back or [q0]
        return None

    def _lowest_point(self, name: str) -> float:
        """World z of the object's lowest point (its footprint prism's lowest corner)."""
        return float(self._prism_corners(name)[:, 2].min())

    def _bin_spots(self) -> list[tuple[float, float]]:
        """Where over the bin to let go, best first: the bin's quarters and its centre, lowest
        pile first (objects dropped on one spot pile up, the top of the pile stands above the
        rim, and the next object bounces off it and out), the quarters in turn where the piles
        are level. Each quarter is as far out as the held object, lying along the bin, fits
        inside the walls."""
        from tamp_rearr.sim.footprint import long_axis, place

        (bx, by), (lx, ly, _) = self.wcfg.bin_center, self.wcfg.bin_size
        fp = np.asarray(self.models[self.held].footprint)
        a = long_axis(fp)
        length = float(np.ptp(fp @ np.array([np.cos(a), np.sin(a)])))
        width = float(np.ptp(fp @ np.array([-np.sin(a), np.cos(a)])))
        # The object hangs off the TCP by as much as the grasp was off its centre (a rim grasp).
        p = self.world.planar_pose(self.held)
        centre = place(fp, p.x, p.y, p.yaw).mean(axis=0)
        off = float(np.hypot(*(centre - self.world.tcp_pose().translation()[:2])))
        along, across = (lx, ly) if lx >= ly else (ly, lx)
        room_along = max(0.0, min(along / 4, (along - length) / 2 - BIN_WALL_MARGIN - off))
        room_across = max(0.0, min(across / 4, (across - width) / 2 - BIN_WALL_MARGIN - off))
        spots = []
        for k in range(len(BIN_SPOTS)):
            sx, sy = BIN_SPOTS[(self.discards + k) % len(BIN_SPOTS)]
            dx, dy = (sx * room_along, sy * room_across) if lx >= ly else (sy * room_across, sx * room_along)
            spots.append((bx + dx, by + dy))
        spots.append((bx, by))
        # What lies within half the held object's width of a spot is under it when it comes down.
        pile = self._bin_contents()

        def pile_height(spot) -> float:
            return max((top for outline, top in pile if _distance_to(outline, *spot) < width / 2), default=0.0)

        return sorted(spots, key=lambda spot: round(pile_height(spot), 2))  # stable: ties keep the turn

    def _bin_contents(self) -> list[tuple[np.ndarray, float]]:
        """Outline and top (m above the table) of each object already lying in the bin."""
        from tamp_rearr.sim.metrics import in_bin

        return [self._outline(name) for name in self.world.in_scene()
                if name != self.held and in_bin(self.world.centre_pose(name), self.wcfg)]

    def _bin_yaws(self) -> list[float]:
        """Hand yaws to try over the bin, best first: those that lay the held object's long
        side along the bin's long side (a 20 cm screwdriver dropped across a 24 cm bin can
        bounce onto the rim and stay there), then the hand's yaw as it is, then the axes."""
        from tamp_rearr.sim.footprint import long_axis

        tcp = self.world.tcp_pose().rotation().matrix()
        yaw_now = float(np.arctan2(tcp[1, 0], tcp[0, 0]))
        lx, ly, _ = self.wcfg.bin_size
        bin_axis = 0.0 if lx >= ly else np.pi / 2
        held_axis = self.world.planar_pose(self.held).yaw + long_axis(self.models[self.held].footprint)
        # Turning the hand by d turns what it holds by d (about the vertical).
        d = float(np.arctan2(np.sin(2 * (bin_axis - held_axis)), np.cos(2 * (bin_axis - held_axis)))) / 2
        aligned = [yaw_now + d, yaw_now + d + np.pi]
        return [float(np.arctan2(np.sin(y), np.cos(y))) for y in aligned + [yaw_now, 0.0, np.pi / 2, -np.pi / 2]]

    def release(self) -> MotionOutcome:
        """Open the jaw where the hand is (a last resort when nothing can be carried anywhere)."""
        out = MotionOutcome("RELEASE", True, "opened in place", self.world.finger_width())
        self._release(out, extra=0.3)
        self.go_observe(out)
        return self._finish(out)

    def _let_swing_die(self, out: MotionOutcome) -> None:
        """Hold still until the held object stops swinging in the jaw (at most SWING_WAIT s): a
        tall bottle carried briskly still leaned 5 degrees at the end of the descent and fell
        over when let go."""
        waited = 0.0
        while waited < SWING_WAIT and self.world.max_speed([self.held]) > SWING_SPEED:
            self.world.advance(0.02)
            waited += 0.02
        out.sim_time += waited

    def _release(self, out, extra: float = 0.0, finger: float = FINGERS_OPEN) -> None:
        self._fingers(finger, OPEN_TIME + extra, out)
        self.held = None
        self.grasp_tcp_height = None

    def push(self, x: float, y: float, theta: float, disturb: bool = False) -> MotionOutcome:
        """A straight push of `push_length` from (x, y) along theta with closed fingers, the
        jaw across the push direction, at `push_height`. Refused, with nothing moved, when
        other objects rest on what the stroke's line meets (it would slide out from under
        them, as a lifted one would), unless `disturb`."""
        out = MotionOutcome("PUSH", False, "", self.world.finger_width())
        if self.held is not None:
            out.reason = "holding an object"
            return self._finish(out)
        c = self.cfg
        z = c.push_height
        end = (x + c.push_length * np.cos(theta), y + c.push_length * np.sin(theta))
        if not disturb:
            under = self._objects_along((x, y), end, 0.0)
            on_top = sorted({o for n in under for o in self.world.resting_on(n)})
            if on_top:
                return self._refused_for(on_top, f"what the push meets ({', '.join(under)})", "pushing", out)
        scene = self._scene()
        hand_scene = self._scene(exclude=self._pushed_along((x, y), end))
        above = (x, y, z + c.approach_height)
        # The closed jaw is the same pusher turned by pi: either hand yaw will do, and the
        # wrist's joint limit often leaves only one of them reachable.
        reasons = []
        for yaw in (theta, theta + np.pi):
            yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
            pre = self._ik(scene, above, yaw, Q_READY, 0.005, FINGERS_CLOSED, out)
            if not pre.success:
                reasons.append(f"push start unreachable: {pre.reason}")
                continue
            down = self._straight(scene, above, (x, y, z), yaw, pre.q_arm, FINGERS_CLOSED, out, pieces=3)
            stroke = down and self._straight(scene, (x, y, z), (end[0], end[1], z), yaw, down[-1], FINGERS_CLOSED,
                                             out, pieces=4)
            lift = stroke and self._straight(scene, (end[0], end[1], z), (end[0], end[1], z + c.approach_height),
                                             yaw, stroke[-1], FINGERS_CLOSED, out, pieces=2)
            if not (down and stroke and lift):
                reasons.append(f"yaw {yaw:.2f}: push path beyond the joint limits")
                continue
            # The closed fingers must come down on the table, not on an object: driven into a
            # flat box by the arm's gains, they pressed it through the table. (The hand's body,
            # 6 cm up, may meet a tall object it is about to push.)
            q_start = np.r_[down[-1], FINGERS_CLOSED, FINGERS_CLOSED]
            if scene.clearance(q_start, skip=self._bodies_but_fingers(scene)) < -PUSH_START_OVERLAP:
                reasons.append(f"yaw {yaw:.2f}: the push would start on top of an object")
                continue
            # The fingers are meant to touch what they push; the rest of the hand is not. At
            # push height its body is 8 cm up and 20 cm wide: it would sweep a tall neighbour
            # standing beside the stroke off its feet (one fell off the table that way).
            clearance = min(hand_scene.clearance(np.r_[q, FINGERS_CLOSED, FINGERS_CLOSED], skip=FINGER_BODIES)
                            for q in down + stroke + lift)
            if clearance >= PUSH_HAND_CLEARANCE:
                break
            reasons.append(f"yaw {yaw:.2f}: the hand (not the fingers) would hit a neighbour beside the stroke")
        else:
            out.reason = "; ".join(reasons)
            return self._finish(out)
        self._fingers(FINGERS_CLOSED, 0.3, out)
        plan = self._transfer(scene, pre.q_arm, FINGERS_CLOSED, out, yaw)
        if not plan.success:
            out.reason = plan.reason
            return self._finish(out)
        out.executed = True
        if not self._follow_waypoints(down, FINGERS_CLOSED, out, fraction=0.3, stop=self._landed_on_top):
            # Something the planning scene did not show (an object moved since) is under the
            # fingers: back up rather than press on.
            self._follow_waypoints([pre.q_arm], FINGERS_CLOSED, out, fraction=0.3)
            self.go_observe(out)
            out.reason = "the fingers came down on an object at the push start: push abandoned"
            return self._finish(out)
        self._follow_waypoints(stroke, FINGERS_CLOSED, out, fraction=0.25)
        self._follow_waypoints(lift, FINGERS_CLOSED, out, fraction=0.3)
        self._fingers(FINGERS_OPEN, 0.2, out)
        self.go_observe(out)
        out.reason = "pushed"
        return self._finish(out)


def _distance_to(poly: np.ndarray, x: float, y: float) -> float:
    """Distance from (x, y) to a convex polygon (0 inside it)."""
    if _contains(poly, x, y):
        return 0.0
    p = np.array([x, y])
    best = np.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def _contains(poly: np.ndarray, x: float, y: float) -> bool:
    """Point in a counter-clockwise convex polygon."""
    edges = np.roll(poly, -1, axis=0) - poly
    rel = np.array([x, y]) - poly
    return bool(np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= 0))
