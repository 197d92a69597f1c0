"""The privileged oracle policy: the upper bound the learned agent is measured against.

It reads simulator truth through `SimEnv.privileged_state()` (the one place in the policy
package allowed to) and acts through the same primitives as the learned agent:

1. non-targets still on the table go to the bin, easiest first (fewest close neighbours);
2. targets whose goal spot is free go to their goal, placed with the measured in-hand pose
   so the object (not just the hand) lands on the goal;
3. when every remaining target's goal is occupied by another target (a swap cycle), one
   target goes to a buffer spot (free, clear of every goal footprint), which frees a goal,
   and it is brought home later;
4. an object no grasp can reach is pushed away from its neighbours to singulate it (not a
   target within the completion tolerance of its goal, which a push could only take farther).

A failure (a grasp that closes on nothing, an unreachable placement) is recorded by the
environment; the oracle re-reads the state and goes on until every target is home and
every other object is in the bin, or the step budget is spent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp_rearr.sim.env import Action, SimEnv
from tamp_rearr.sim.footprint import inside, overlap, place
from tamp_rearr.sim.metrics import POSITION_TOLERANCE, in_bin, yaw_error
from tamp_rearr.sim.world import planar_transform

HOME_POSITION_TOL = 0.015  # m: a target this close to its goal (and within the yaw tolerance) is done
HOME_YAW_TOL = np.radians(10.0)
MAX_JAW = 0.075  # m: widest object span the 8 cm jaw closes on reliably
MAX_FAILURES_PER_OBJECT = 3
HOME_OVERLAP = 0.003  # m an object at its own goal may reach into another's goal (placement error)
# After this many placements, a target within the completion tolerance (5 cm) is left alone:
# re-placing it chases the last centimetre for ever (a lying cylinder rolls a little).
MAX_PLACEMENTS = 2
# When the goal's yaw cannot be planned (a wrist limit, the hand against a neighbour), the
# goal is tried at the yaws the object looks the same at (its symmetry), then turned by these
# (degrees): the paper's completion is by position. Without them a strawberry and a gelatin box
# went from their pick-up spot to their goal and back three times each (3-7 swap episodes 12
# and 17), and their episodes were lost.
PLACE_TURNS_DEG = (-20, 20, -45, 45, -90, 90)
MAX_GOAL_YAWS = 8  # placements tried per goal (failed plans are logged steps)
# The look-ahead (`_would_block`): a goal farther than half the hand's 21 cm (plus half the
# other object's length) from another target's grasp or goal cannot put the hand in its way,
# nor can one lower than that target plus LOOKAHEAD_TALLER (m); grasps tried per question.
HAND_HALF_LENGTH = 0.11
LOOKAHEAD_TALLER = 0.0
LOOKAHEAD_GRASPS = 3
# Buffer spots offered for a target, nearest first, and how far apart (m): the nearest free one
# was beyond the wrist's limits for a mustard bottle, which then went home, in the way.
BUFFER_SPOTS = 5
BUFFER_SPACING = 0.05


@dataclass(frozen=True)
class GraspCandidate:
    x: float
    y: float
    z: float
    theta: float  # jaw yaw (TCP yaw)


def grasp_candidates(model, pose, X=None) -> list[GraspCandidate]:
    """Top-down grasps of an object at a planar pose, best first: across its narrow axis at
    the footprint centre; across the other axis if it fits; rim grasps for hollow objects.
    With its full pose X, an object that has rolled or tipped is grasped at its middle, at
    the height it really reaches."""
    top = pose.z + model.height
    if X is not None:
        R = X.rotation().matrix()
        if R[2, 2] < np.cos(np.radians(20)):
            mid = X.translation() + R @ np.array([0.0, 0.0, model.height / 2])
            z = max(0.012, mid[2] + model.height / 2 - 0.03)
            return [GraspCandidate(float(mid[0]), float(mid[1]), z, float(pose.yaw + k * np.pi / 4))
                    for k in range(4)]
    fp = model.footprint
    centre = _area_centroid(fp)  # nearer the centre of mass than the mean of the hull's vertices
    _, _, vt = np.linalg.svd(fp - centre)
    out = []
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    R = np.array([[c, -s], [s, c]])
    if not model.hollow:
        z = max(0.012, top - 0.03)
        # First choice: across the narrow axis through the centre of mass, where the grasp
        # balances the object. (The axes come from the hull's vertices, so which is "narrow"
        # is decided by the spans, not by the order of the singular values.)
        com = np.asarray(model.com[:2], dtype=float)
        narrow = min((vt[0], vt[1]), key=lambda axis: np.ptp(fp @ axis))
        scored = [(-1.0, com, narrow)] if 0.0 < _span(fp, com, narrow) <= MAX_JAW else []
        for jaw, along in ((vt[1], vt[0]), (vt[0], vt[1])):
            half = 0.5 * np.ptp(fp @ along)
            # Points along the object: a tool is best held by its handle, where the hull is
            # widest across (but still within the jaw), not by the shaft at its centroid.
            for t in (0.0, -0.3, 0.3, -0.55, 0.55):
                point = centre + t * half * along
                span = _span(fp, point, jaw)
                if 0.0 < span <= MAX_JAW:
                    scored.append((-span + 0.01 * abs(t), point, jaw))
        scored.sort(key=lambda item: item[0])
        for _, point, jaw in scored:
            cx, cy = R @ point + (pose.x, pose.y)
            d = R @ jaw
            # The jaw closes along the TCP's y axis, which points at the TCP's yaw - pi/2.
            out.append(GraspCandidate(float(cx), float(cy), z, float(np.arctan2(d[1], d[0]) + np.pi / 2)))
    else:
        z = max(0.012, top - 0.012)  # just below the rim: the fingers straddle the wall
        for angle in np.radians([180.0, 90.0, 270.0, 135.0, 225.0, 45.0, 315.0, 0.0]):
            d = np.array([np.cos(angle), np.sin(angle)])
            reach = float(np.max(fp @ d)) - 0.004  # the wall's middle, just inside the rim
            px, py = R @ (d * reach) + (pose.x, pose.y)
            dw = R @ d
            out.append(GraspCandidate(float(px), float(py), z, float(np.arctan2(dw[1], dw[0]) + np.pi / 2)))
    return out


def _area_centroid(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    if abs(area) < 1e-12:
        return poly.mean(axis=0)
    return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)


def _span(poly: np.ndarray, point: np.ndarray, direction: np.ndarray) -> float:
    """Length of the chord of a convex polygon through `point` along `direction`."""
    lo, hi = -np.inf, np.inf
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward for counter-clockwise
    for a, n in zip(poly, normals):
        denom = n @ direction
        num = n @ (a - point)
        if abs(denom) < 1e-12:
            if num < 0:
                return 0.0
            continue
        t = num / denom
        if denom > 0:
            hi = min(hi, t)
        else:
            lo = max(lo, t)
    return float(max(0.0, hi - lo))


class OraclePolicy:
    name = "oracle"

    def __init__(self, rng: np.random.Generator | None = None):
        self.rng = rng or np.random.default_rng(0)
        self.goal_failed = self.spot_failed = None  # per hold; see run()

    # -- episode ---------------------------------------------------------------------------
    def run(self, env: SimEnv) -> None:
        failures: dict = {}
        self.placements: dict = {}
        self.goal_failed = None  # the held target not to take home this hold (its goal failed, or a buffer did)
        self.spot_failed = None  # the buffer spot that has just failed to plan, this hold
        # Objects no grasp could reach in the scene as it is; forgotten once anything moves.
        self.unreachable: set = set()
        # Objects whose grasps the motion layer refused because others rest on them (those go
        # first), and those the oracle lifts anyway: when nothing else is left to do, what
        # rests on them cannot be taken off.
        self.propping: set = set()
        self.may_disturb: set = set()
        executed = 0
        while env.budget_left > 0:
            now = sum(1 for s in env.log if s.executed)
            if now != executed:
                executed, self.unreachable, self.propping = now, set(), set()
            state = env.privileged_state()
            if state["held"] is not None:  # a placement failed: put it somewhere sensible
                self._settle_held(env, state, failures)
                continue
            todo = self._pending(state)
            if not todo["non_targets"] and not todo["targets"]:
                return
            if not self._step(env, state, todo, failures):
                if self.propping - self.may_disturb:
                    self.may_disturb |= self.propping
                    self.unreachable -= self.propping
                    continue
                return  # nothing left that any primitive can do

    def _pending(self, state) -> dict:
        spec, poses = state["spec"], state["poses"]
        binned = _binned(state)
        non_targets = [n for n in spec.non_targets if n not in binned and poses[n].z > -0.05]
        targets = []
        for t in spec.targets:
            p, g = poses[t], spec.goal_poses[t]
            if p.z < -0.05 or t in binned:
                continue  # lost: nothing the oracle can do about it
            dist = _goal_distance(spec, t, p)
            turned = yaw_error(p.yaw, g.yaw, state["models"][t].symmetry) > HOME_YAW_TOL
            settled = self.placements.get(t, 0) >= MAX_PLACEMENTS and dist <= POSITION_TOLERANCE
            if (dist > HOME_POSITION_TOL or turned) and not settled:
                targets.append(t)
        return {"non_targets": non_targets, "targets": targets}

    def _step(self, env, state, todo, failures) -> bool:
        poses, models = state["poses"], state["models"]
        usable = lambda names: [n for n in names if failures.get(n, 0) < MAX_FAILURES_PER_OBJECT  # noqa: E731
                                and n not in self.unreachable]
        # 1. Clear the non-targets, the least crowded first.
        for name in sorted(usable(todo["non_targets"]), key=lambda n: self._crowding(n, poses, models)):
            if self._pick(env, state, name, ("bin",), failures, "discard non-target"):
                return True
        # 2. Targets whose goal is free go home; one that would stand in the hand's way to
        # another target (its grasp or its goal) waits until that one is home.
        free = sorted((t for t in usable(todo["targets"]) if not self._goal_blockers(t, state)),
                      key=lambda n: self._crowding(n, poses, models))
        waiting = []
        for t in free:
            if self._would_block(env, state, t, todo["targets"]):
                waiting.append(t)
            elif self._pick(env, state, t, ("goal",), failures, "target to its goal"):
                return True
        # 3. A swap cycle (or goals blocked by unmovable things): buffer one blocking target.
        blocked = [t for t in usable(todo["targets"]) if t not in free]
        for t in blocked:
            for blocker in self._goal_blockers(t, state):
                if blocker in state["spec"].targets and blocker in todo["targets"] and \
                        failures.get(blocker, 0) < MAX_FAILURES_PER_OBJECT:
                    if self._pick(env, state, blocker, ("buffer",), failures, f"buffer: it blocks {t}'s goal"):
                        return True
        # 3b. Nothing else moved: the waiting targets go home after all.
        for t in waiting:
            if self._pick(env, state, t, ("goal",), failures, "target to its goal"):
                return True
        # 4. Nothing graspable: push a stuck object away from its neighbours. Not a target within
        # the completion tolerance of its goal: a push can only take it farther (16-20 episode 1
        # at c6bd22a: a pudding box placed a little off its goal, then boxed in by a brick placed
        # beside it, was pushed three times and ended 12 cm away).
        stuck = [n for n in todo["non_targets"] + [t for t in todo["targets"] if not self._near_home(t, state)]
                 if failures.get(n, 0) < MAX_FAILURES_PER_OBJECT]
        for name in stuck:
            if self._push_out(env, state, name, failures):
                return True
        if stuck:
            for name in stuck:
                failures[name] = failures.get(name, 0) + 1
            return True
        return False

    @staticmethod
    def _near_home(name, state) -> bool:
        return _goal_distance(state["spec"], name, state["poses"][name]) <= POSITION_TOLERANCE

    # -- geometry -----------------------------------------------------------------------------
    @staticmethod
    def _fp(models, name, pose):
        return place(models[name].footprint, pose.x, pose.y, pose.yaw)

    def _crowding(self, name, poses, models) -> int:
        mine = self._fp(models, name, poses[name])
        return sum(1 for n, p in poses.items() if n != name and p.z > -0.05
                   and overlap(mine, self._fp(models, n, p), gap=0.03))

    def _goal_blockers(self, target, state) -> list[str]:
        """Objects on or within 5 mm of the target's goal footprint; an object at its own goal
        only if it reaches HOME_OVERLAP into it. The generator leaves goals as little as 3 mm
        apart (`episode.min_gap`): a screwdriver placed home 'blocked' a brick's goal beside it
        for the rest of 3-7 swap episode 2."""
        spec, poses, models = state["spec"], state["poses"], state["models"]
        goal = self._fp(models, target, spec.goal_poses[target])

        def home(n, p):
            return _goal_distance(spec, n, p) <= HOME_POSITION_TOL

        binned = _binned(state)
        return [n for n, p in poses.items() if n != target and p.z > -0.05 and n not in binned
                and overlap(goal, self._fp(models, n, p), gap=-HOME_OVERLAP if home(n, p) else 0.005)]

    def _would_block(self, env, state, target, pending, at=None) -> str | None:
        """What another pending target would lose if `target` stood at `at` (default: its
        goal): the grasp where it lies now ("U's grasp") or its own goal ("U's goal"), each
        reachable with `target` gone but not with it there (the planner decides, with the pose
        assumed); None if nothing. A standing mustard bottle 8-10 cm from a strawberry's goal
        kept the hand from it at every yaw (3-7 swap episode 17)."""
        spec, poses, models = state["spec"], state["poses"], state["models"]
        goal = spec.goal_poses[target] if at is None else at
        there = planar_transform(goal)
        outline = self._fp(models, target, goal)
        for other in pending:
            # Only a neighbour standing taller than the object grasped reaches the hand's body
            # (the planner is asked only then: each question builds planning scenes).
            if other == target or models[target].height < models[other].height + LOOKAHEAD_TALLER:
                continue
            reach = HAND_HALF_LENGTH + 0.5 * float(np.ptp(models[other].footprint, axis=0).max())
            for where, pose, X in (("grasp", poses[other], state["X"][other]),
                                   ("goal", spec.goal_poses[other], None)):
                square = place(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * reach, pose.x, pose.y, 0.0)
                if not overlap(outline, square):
                    continue  # beyond the hand's length at any yaw
                without = {target: None} if X is not None else {target: None, other: planar_transform(pose)}
                grasps = [Action("GRASP", c.x, c.y, c.z, c.theta)
                          for c in grasp_candidates(models[other], pose, X)[:LOOKAHEAD_GRASPS]]
                # The grasp's two poses only (a look-ahead runs every step; the descent between
                # them, many IK solves, is checked when the grasp is taken).
                if not env.privileged_any_grasp_feasible(grasps, without, quick=True):
                    continue  # out of reach either way: not this target's doing
                if not env.privileged_any_grasp_feasible(grasps, {**without, target: there}, quick=True):
                    return f"{other}'s {where}"
        return None

    def _buffer_spots(self, name, state, env=None, pending=()) -> list:
        """Free spots for `name` (at its current yaw), clear of every object and every goal,
        nearest first and at least BUFFER_SPACING apart, at most BUFFER_SPOTS; with `env`, the
        nearest where it would not stand in the hand's way to a `pending` target (`_would_block`)
        goes first."""
        spec, poses, models, cfg = state["spec"], state["poses"], state["models"], state["world_config"]
        yaw = poses[name].yaw
        binned = _binned(state)
        blocked = [self._fp(models, n, p) for n, p in poses.items() if n != name and p.z > -0.05
                   and n not in binned]
        blocked += [self._fp(models, t, g) for t, g in spec.goal_poses.items()]
        free = []
        for x in np.arange(cfg.workspace_x[0] + 0.04, cfg.workspace_x[1] - 0.04, 0.02):
            for y in np.arange(cfg.workspace_y[0] + 0.04, cfg.workspace_y[1] - 0.04, 0.02):
                poly = place(models[name].footprint, x, y, yaw)
                if not inside(poly, cfg.workspace_x, cfg.workspace_y, 0.01):
                    continue
                if any(overlap(poly, b, gap=0.02) for b in blocked):
                    continue
                free.append((float(np.hypot(x - poses[name].x, y - poses[name].y)), float(x), float(y)))
        # Standing on the table (the look-ahead assumes it there), not at the height it is held at.
        rest = spec.goal_poses[name].z if name in spec.goal_poses else 0.0
        spots = []
        for _, x, y in sorted(free):
            if all(np.hypot(x - a.x, y - a.y) >= BUFFER_SPACING for a in spots):
                spots.append(type(poses[name])(x, y, rest, yaw))
                if len(spots) == BUFFER_SPOTS:
                    break
        if env is not None:  # the nearest spot out of every other target's way first
            others = [t for t in pending if t != name]
            clear = next((p for p in spots if not self._would_block(env, state, name, others, at=p)), None)
            if clear is not None:
                spots = [clear] + [p for p in spots if p is not clear]
        return spots

    # -- actions ------------------------------------------------------------------------------
    def _pick(self, env, state, name, purpose, failures, why) -> bool:
        """Grasp `name` and follow through (bin, goal or buffer). True if the arm did something.
        A grasp is taken only if what follows can be planned too: the goal at one of its yaws
        (`goal_yaws`, in order), one of the buffer spots, or the bin."""
        poses, models, spec = state["poses"], state["models"], state["spec"]
        pose = poses[name]
        if purpose[0] == "goal":
            goal = spec.goal_poses[name]
            dests = [type(goal)(goal.x, goal.y, goal.z, yaw) for yaw, _ in goal_yaws(goal.yaw, models[name].symmetry)]
        elif purpose[0] == "buffer":
            dests = self._buffer_spots(name, state, env, self._pending(state)["targets"])
        else:
            dests = [None]
        cands = grasp_candidates(models[name], pose, state["X"][name])
        k = failures.get(name, 0) % max(1, len(cands))
        # A brick 31 cm from the robot's base could be grasped every way, but no grasp let the
        # wrist turn it to its goal's yaw, and it stayed where it was (3-7 swap episode 2).
        for index, dest in enumerate(dests):
            for cand in cands[k:] + cands[:k]:  # after a failed grasp, lead with the next candidate
                then = ("bin",)
                if dest is not None:
                    # Where the TCP must go for the object to land on dest, if the grasp holds the
                    # object where the candidate says.
                    then = ("place", *_tcp_for(dest, pose, cand))
                action = Action("GRASP", cand.x, cand.y, cand.z, cand.theta, then, disturb=name in self.may_disturb)
                if not env.privileged_grasp_feasible(action):
                    continue  # unreachable this way: try the next grasp (checked without acting)
                record = env.execute(action, {"policy": "oracle", "object": name, "why": why})
                if not record.executed and record.decision.get("rests_on_it"):
                    self.propping.add(name)  # every grasp of it would be refused: the others first
                    self.unreachable.add(name)
                    return False
                if not record.executed:
                    continue
                if not record.success:
                    failures[name] = failures.get(name, 0) + 1
                    return True
                self._follow_through(env, name, dest, failures, why, first=index)
                return True
        self.unreachable.add(name)
        return False

    def _follow_through(self, env, name, dest, failures, why, first: int = 0) -> None:
        state = env.privileged_state()
        self.goal_failed = self.spot_failed = None
        if dest is None:
            env.execute(Action("DISCARD"), {"policy": "oracle", "object": name, "why": why})
            return
        if why == "target to its goal":
            goal = state["spec"].goal_poses[name]
            if not self._place_home(env, state, name, goal, {"policy": "oracle", "object": name}, first):
                failures[name] = failures.get(name, 0) + 1
                self.goal_failed = name  # every goal yaw was tried: _settle_held goes to a buffer
            return
        x, y, yaw = _tcp_from_in_hand(dest, state["X_TO"])
        record = env.execute(Action("PLACE", x, y, 0.0, yaw), {"policy": "oracle", "object": name, "why": why})
        if not record.executed:
            failures[name] = failures.get(name, 0) + 1
            self.goal_failed = name  # it was bound for a buffer: _settle_held tries the other spots
            self.spot_failed = dest

    def _place_home(self, env, state, name, goal, tag, first: int = 0) -> bool:
        """Place the held target on its goal: at the goal's yaw, else at a yaw it looks the same
        at, else turned (`goal_yaws`, from its `first`: those before it were found out of reach
        when the grasp was chosen). True if a placement was executed."""
        for yaw, turned in goal_yaws(goal.yaw, state["models"][name].symmetry)[first:]:
            x, y, tcp_yaw = _tcp_from_in_hand(type(goal)(goal.x, goal.y, goal.z, yaw), state["X_TO"])
            why = "target to its goal, turned (its goal's yaw cannot be planned)" if turned else "target to its goal"
            if env.execute(Action("PLACE", x, y, 0.0, tcp_yaw), {**tag, "why": why}).executed:
                # Turned, it stays: its goal's yaw could not be reached, and it is home by position.
                self.placements[name] = MAX_PLACEMENTS if turned else self.placements.get(name, 0) + 1
                return True
            if env.budget_left <= 0:
                break
        return False

    def _settle_held(self, env, state, failures) -> None:
        """Something is still in the hand (its placement failed): bin it if it is not a target,
        else take it to its goal or a buffer spot; if nothing can be reached, put it down."""
        name = state["held"]
        tag = {"policy": "oracle", "object": name}
        if name in state["spec"].non_targets:
            if env.execute(Action("DISCARD"), {**tag, "why": "held non-target"}).executed:
                return
        else:
            pending = self._pending(state)["targets"]
            if self.goal_failed != name and not self._goal_blockers(name, state) and \
                    not self._would_block(env, state, name, pending) and \
                    self._place_home(env, state, name, state["spec"].goal_poses[name], tag):
                return
            for spot in self._buffer_spots(name, state, env, pending):
                failed = self.spot_failed
                if failed is not None and np.hypot(spot.x - failed.x, spot.y - failed.y) < 0.01:
                    continue  # it has just failed to plan
                x, y, yaw = _tcp_from_in_hand(spot, state["X_TO"])
                if env.execute(Action("PLACE", x, y, 0.0, yaw), {**tag, "why": "held target to a buffer"}).executed:
                    return
                if env.budget_left <= 0:
                    break
        failures[name] = failures.get(name, 0) + 1
        # Last resort: straight down where it is and let go, or, if even that cannot be
        # planned, open the jaw right here.
        tcp = state["tcp"]
        R = tcp.rotation().matrix()
        record = env.execute(Action("PLACE", float(tcp.translation()[0]), float(tcp.translation()[1]), 0.0,
                                    float(np.arctan2(R[1, 0], R[0, 0]))),
                             {**tag, "why": "cannot carry it anywhere: put it down here"})
        if not record.executed:
            env.execute(Action("RELEASE"), {**tag, "why": "cannot move with it: open the jaw here"})

    def _push_out(self, env, state, name, failures) -> bool:
        poses, models = state["poses"], state["models"]
        p = poses[name]
        binned = _binned(state)
        others = np.array([(q.x, q.y) for n, q in poses.items() if n != name and q.z > -0.05 and n not in binned])
        if len(others) == 0:
            return False
        cfg = state["world_config"]
        centre = np.array([np.mean(cfg.workspace_x), np.mean(cfg.workspace_y)])
        inner = (cfg.workspace_x[0] + 0.08 <= p.x <= cfg.workspace_x[1] - 0.08
                 and cfg.workspace_y[0] + 0.08 <= p.y <= cfg.workspace_y[1] - 0.08)
        # Near an edge, push back towards the middle; inside, away from the neighbours.
        away = (centre - (p.x, p.y)) if not inner else np.array([p.x, p.y]) - others.mean(axis=0)
        theta = float(np.arctan2(away[1], away[0]))
        # Start just behind the object's far side from the push direction.
        d = np.array([np.cos(theta), np.sin(theta)])
        back = float(np.max(self._fp(models, name, p) @ -d) - np.array([p.x, p.y]) @ -d) + 0.025
        record = env.execute(Action("PUSH", p.x - back * np.cos(theta), p.y - back * np.sin(theta), 0.0, theta),
                             {"policy": "oracle", "object": name, "why": "singulate: no grasp reaches it"})
        failures[name] = failures.get(name, 0) + 1  # pushes count too, so they cannot repeat for ever
        return record.executed


def goal_yaws(goal_yaw: float, symmetry: int) -> list[tuple[float, bool]]:
    """Yaws to place an object at for its goal, (yaw, turned), at most MAX_GOAL_YAWS: the goal's,
    then those its yaw symmetry makes the same (every 45 degrees for a round object), then
    PLACE_TURNS_DEG off the goal's (turned: a rotation error, but home by position)."""
    same = [k * np.pi / 4 for k in range(1, 8)] if symmetry == 0 else \
        [k * 2 * np.pi / symmetry for k in range(1, max(symmetry, 1))]
    out = [(goal_yaw, False)] + [(goal_yaw + d, False) for d in same]
    if symmetry != 0:
        out += [(goal_yaw + np.radians(d), True) for d in PLACE_TURNS_DEG
                if yaw_error(goal_yaw + np.radians(d), goal_yaw, symmetry) > 1e-6]
    return [(float(np.arctan2(np.sin(y), np.cos(y))), t) for y, t in out][:MAX_GOAL_YAWS]


def _tcp_releasing_at(dest, ox: float, oy: float, oyaw: float) -> tuple[float, float, float]:
    """TCP (x, y, yaw) at release that puts the object at `dest`, given where the object sits
    in the TCP's planar frame: origin (ox, oy), yaw oyaw relative to the TCP's yaw."""
    tyaw = dest.yaw - oyaw
    ct, st = np.cos(tyaw), np.sin(tyaw)
    return float(dest.x - (ct * ox - st * oy)), float(dest.y - (st * ox + ct * oy)), float(tyaw)


def _tcp_for(dest, pose, cand) -> tuple[float, float, float]:
    """Release TCP for `dest` if the object stays in the hand as it was at the grasp
    candidate (object at `pose`, TCP at `cand`)."""
    c, s = np.cos(cand.theta), np.sin(cand.theta)
    dx, dy = pose.x - cand.x, pose.y - cand.y
    return _tcp_releasing_at(dest, c * dx + s * dy, -s * dx + c * dy, pose.yaw - cand.theta)


def _tcp_from_in_hand(dest, X_TO) -> tuple[float, float, float]:
    """Release TCP for `dest` from the measured in-hand pose X_TO (object in the TCP frame).
    The TCP points down (its frame is turned by pi about x), so the object's y offset and its
    relative yaw change sign in the planar frame that follows the TCP's yaw."""
    R = X_TO.rotation().matrix()
    p = X_TO.translation()
    return _tcp_releasing_at(dest, p[0], -p[1], -float(np.arctan2(R[1, 0], R[0, 0])))


def _goal_distance(spec, name: str, pose) -> float:
    """Planar distance (m) from an object's pose to its goal; infinite for a non-target."""
    g = spec.goal_poses.get(name)
    return float(np.hypot(pose.x - g.x, pose.y - g.y)) if g is not None else float("inf")


def _binned(state) -> set:
    """Names of the objects in the bin, by where their centres are (`World.centre_pose`), as
    the episode's metric counts them."""
    cfg = state["world_config"]
    return {n for n, c in state["centres"].items() if in_bin(c, cfg)}
