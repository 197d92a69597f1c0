"""The environment a policy acts in: observe, execute an action, goal image, budget.

`SimEnv` implements it with the Drake world; a real robot would implement the same methods.
Policies see images and action outcomes only. `privileged_state()` (object poses, targets,
goals) exists for the oracle policy alone and is named so that any other use stands out.
`snapshot()` and `restore()` (simulator truth too) serve the runner, which logs the state
after every step so that an episode can be rebuilt at any step; no policy calls them.

Every executed action is logged as a `StepRecord`; faults (a failed grasp, an infeasible
plan, a push that moves nothing, an object knocked off the table, a dropped object) are
outcomes in that log, never exceptions.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from tamp_rearr.config import Scenario
from tamp_rearr.motion.primitives import MIN_GRASP_Z, PandaPrimitives
from tamp_rearr.sim.episode import EpisodeGenerator
from tamp_rearr.sim.metrics import TOPPLE_TILT, EpisodeResult, evaluate, in_bin
from tamp_rearr.types import Observation

ACTIONS = ("GRASP", "PUSH", "PLACE", "DISCARD", "RELEASE")
# Attempts (executed or not) per action of the step budget: planning failures cost no action,
# but they cannot go on for ever.
FAILED_PLANS_PER_ACTION = 3


def push_signal(before_depth: np.ndarray, after_depth: np.ndarray, motion) -> tuple[int, bool]:
    """The paper's push signal: (depth pixels that changed by more than push_depth_change,
    whether at least push_changed_pixels did)."""
    changed = int(np.count_nonzero(np.abs(after_depth - before_depth) > motion.push_depth_change))
    return changed, changed >= motion.push_changed_pixels


def budget_left(log, step_budget: int) -> int:
    """Actions left of an episode's step budget. The budget counts executed actions (the
    paper's planning steps); a plan that failed before anything moved (an unreachable grasp)
    costs none, but such attempts are capped at FAILED_PLANS_PER_ACTION per budgeted action,
    so that an episode ends."""
    executed = sum(1 for s in log if s.executed)
    return min(step_budget - executed, FAILED_PLANS_PER_ACTION * step_budget - len(log))


@dataclass(frozen=True)
class Action:
    """One primitive in world coordinates. GRASP: TCP at (x, y, z), jaw yaw theta; `then` is
    what follows it, for choosing theta or theta + pi (None, ("bin",) or ("place", x, y, yaw)).
    PUSH: start (x, y), direction theta. PLACE: TCP down at (x, y), jaw yaw theta. DISCARD: to
    the bin. RELEASE: open the jaw where the hand is."""

    kind: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    theta: float = 0.0
    then: tuple | None = None
    # GRASP: lift it even when other objects rest on it; PUSH: push what the stroke meets even
    # when others rest on it (by default the motion layer refuses, naming where they are in
    # the step's decision as `rests_on_it`); PLACE: let the held object come down touching its
    # neighbours (put back where it stood wedged between them, the last try before the bin).
    disturb: bool = False
    # PLACE: m the release point may move sideways to keep the held object clear of a neighbour
    # (a spot set aside or put back; 0 for a goal placement, which goes where the goal says).
    slack: float = 0.0

    def __post_init__(self):
        if self.kind not in ACTIONS:
            raise ValueError(f"unknown action {self.kind!r}; expected one of {ACTIONS}")


@dataclass
class StepRecord:
    """Everything one step decided and what came of it (read by logs, notebook, replay)."""

    step: int
    action: dict
    executed: bool
    success: bool
    reason: str
    finger_width: float
    depth_changed_pixels: int | None = None
    plan_times: list = field(default_factory=list)
    sim_time: float = 0.0
    wall_time: float = 0.0
    events: list = field(default_factory=list)
    decision: dict = field(default_factory=dict)  # the policy's own account of its choice

    def to_json(self) -> dict:
        return asdict(self)


class SimEnv:
    def __init__(self, scenario: Scenario, meshcat=None):
        self.scenario = scenario
        self.generator = EpisodeGenerator(scenario, meshcat=meshcat)
        self.world = self.generator.world
        self.models = self.generator.models
        self.robot = PandaPrimitives(self.world, self.models, scenario.world, scenario.motion)
        self.episode = None
        self.log: list[StepRecord] = []
        self.on_step = None  # optional callback(StepRecord), e.g. to stream the log to disk
        self.last_trajectories: list = []  # the arm trajectories the last step executed (for replays)

    # -- the policy's view -----------------------------------------------------------------
    def reset(self, index: int) -> Observation:
        self.episode = self.generator.generate(index)
        self.robot.held = None
        self.robot.discards = 0  # the bin is empty again
        self.log = []
        return self.episode.initial

    def snapshot(self) -> dict:
        """The simulator's state between actions (simulator truth, for restoring an episode at
        a step; no policy reads it): the world's, and what the robot holds and has binned."""
        r = self.robot
        return {"world": self.world.snapshot(), "held": r.held, "discards": r.discards,
                "grasp_tcp_height": r.grasp_tcp_height}

    def restore(self, index: int, steps: list[dict]) -> Observation:
        """Episode `index` as it stood after the logged `steps` (its step log's first lines, as
        JSON; the last one carries the `state` that the runner logs after every step): the
        objects, the arm and what it holds where they were then, the log and the step budget
        as they were. The policy's memory is not here: `run_from_step` hands the agent the one
        logged with the step it goes on from."""
        if not steps:
            return self.reset(index)
        state = steps[-1].get("state")
        if state is None:
            raise ValueError(f"step {steps[-1].get('step')} of the log has no state to restore "
                             "(logged before steps carried their state)")
        self.reset(index)
        self.world.restore(state["world"])
        self.robot.held, self.robot.discards = state["held"], state["discards"]
        self.robot.grasp_tcp_height = state["grasp_tcp_height"]
        known = {f.name for f in fields(StepRecord)}
        self.log = [StepRecord(**{k: v for k, v in s.items() if k in known}) for s in steps]
        return self.observe()

    def goal_observation(self) -> Observation:
        return self.episode.goal

    def observe(self) -> Observation:
        return self.world.render()

    @property
    def holding(self) -> bool:
        """Whether the gripper holds something (the finger width says so, as on a real robot)."""
        return self.robot.held is not None

    @property
    def steps_taken(self) -> int:
        return len(self.log)

    @property
    def budget_left(self) -> int:
        return budget_left(self.log, self.scenario.step_budget)

    def execute(self, action: Action, decision: dict | None = None) -> StepRecord:
        start = time.perf_counter()
        before_depth = self.world.render().depth if action.kind == "PUSH" else None
        before, centres = self._poses(), self._centres()
        tilts = self._tilts()
        held_before = self.robot.held
        r = self.robot
        if action.kind == "GRASP":
            out = r.grasp(action.x, action.y, action.z, action.theta, action.then, action.disturb)
            success = out.held is not None
        elif action.kind == "PUSH":
            out = r.push(action.x, action.y, action.theta, action.disturb)
            success = False
        elif action.kind == "PLACE":
            out = r.place(action.x, action.y, action.theta, action.slack, action.disturb)
            success = out.executed
        elif action.kind == "DISCARD":
            out = r.discard()
            success = out.executed
        else:
            out = r.release()
            success = True
        changed = None
        if action.kind == "PUSH" and out.executed:
            # The paper's push signal: enough of the depth image changed.
            changed, success = push_signal(before_depth, self.world.render().depth, self.scenario.motion)
        record = StepRecord(
            step=len(self.log), action=asdict(action), executed=out.executed, success=success, reason=out.reason,
            finger_width=out.finger_width, depth_changed_pixels=changed, plan_times=list(out.plan_times),
            sim_time=out.sim_time, wall_time=time.perf_counter() - start, events=self._events(before, centres, out, held_before, tilts),
            decision=dict(decision or {}))
        if out.grasp_yaw is not None:
            record.decision.setdefault("grasp_yaw", out.grasp_yaw)
        if out.rests_on_it:
            record.decision["rests_on_it"] = [list(p) for p in out.rests_on_it]
        if out.in_the_way:
            record.decision["in_the_way"] = [list(p) for p in out.in_the_way]
        self.log.append(record)
        self.last_trajectories = list(out.trajectories)
        if self.on_step is not None:
            self.on_step(record)
        return record

    # -- outcome bookkeeping -----------------------------------------------------------------
    def _poses(self) -> dict:
        return {n: self.world.planar_pose(n) for n in self.episode.spec.objects}

    def _centres(self) -> dict:
        return {n: self.world.centre_pose(n) for n in self.episode.spec.objects}

    def _tilts(self) -> dict:
        return {n: self.world.tilt(n) for n in self.episode.spec.objects}

    def _events(self, before: dict, centres_before: dict, out, held_before, tilts_before: dict | None = None) -> list:
        """Things that happened to objects during the step, from simulator truth (`before`: the
        objects' poses before it; `centres_before`: their centres, for the in-bin test)."""
        events = []
        now, centres = self._poses(), self._centres()
        world = self.scenario.world
        if tilts_before is not None:
            # An object the step knocked over (or stood up), in the hand or on the table (not in
            # the bin): one knocked over may lie wider than the jaw afterwards, and the step log
            # says where that happened.
            for name, tilt in self._tilts().items():
                if abs(tilt - tilts_before[name]) > TOPPLE_TILT and before[name].z > -0.05 \
                        and not in_bin(centres[name], world):
                    events.append(f"{name} toppled over" if tilt > tilts_before[name] else f"{name} stood up")
        wx, wy = world.workspace_x, world.workspace_y

        def inside(p) -> bool:  # within 5 cm of the workspace
            return wx[0] - 0.05 <= p.x <= wx[1] + 0.05 and wy[0] - 0.05 <= p.y <= wy[1] + 0.05
        for name, p in now.items():
            was = before[name]
            on_table_before = was.z > -0.05 and not in_bin(centres_before[name], world)
            off = p.z < -0.05 or not (-0.25 <= p.x <= 1.0 and -0.8 <= p.y <= 0.8)
            if off and not (was.z < -0.05):
                events.append(f"{name} fell off the table")
            elif in_bin(centres[name], world) and on_table_before and name != held_before:
                events.append(f"{name} knocked into the bin")
            elif on_table_before and inside(was) and not in_bin(centres[name], world) and not inside(p):
                events.append(f"{name} left the workspace")  # once, when it leaves
        if out.reason.startswith("dropped ") and "while carrying" in out.reason:
            events.append(out.reason)
        return events

    def result(self) -> EpisodeResult:
        symmetry = {n: m.symmetry for n, m in self.models.items()}
        executed = sum(1 for s in self.log if s.executed)
        return evaluate(self.episode.spec, self._poses(), symmetry, self.scenario.world, executed, self._centres(),
                        self._tilts())

    # -- the oracle's view (privileged) ----------------------------------------------------
    def privileged_grasp_feasible(self, action: Action, assume: dict | None = None, quick: bool = False) -> bool:
        """For the oracle: would this GRASP find a reachable, collision-free grasp (and what
        follows) in the scene as it is, or, with `assume` ({name: RigidTransform, or None for
        gone}), in the scene as it would be? `quick`: its pre-grasp and grasp poses only.
        Plans only; nothing moves and nothing is logged."""
        return self.privileged_any_grasp_feasible([action], assume, quick)

    def privileged_any_grasp_feasible(self, actions: list, assume: dict | None = None, quick: bool = False) -> bool:
        """The same for several GRASPs: True if any is feasible (one assumed scene for all)."""
        def plan(action):
            return self.robot.choose_grasp_yaw(action.x, action.y, max(action.z, MIN_GRASP_Z), action.theta,
                                               action.then, quick=quick)[0]

        if not assume:
            return any(plan(a) is not None for a in actions)
        with self.robot.assuming(assume):
            return any(plan(a) is not None for a in actions)

    def privileged_state(self) -> dict:
        """Simulator truth for the oracle policy: spec (targets, goals), current poses (and the
        objects' centres, for the in-bin test), models, and the held object's pose in the TCP frame."""
        held = self.robot.held
        X_TO = None
        if held is not None:
            X_TO = self.world.tcp_pose().inverse() @ self.world.pose(held)
        return {"spec": self.episode.spec, "poses": self._poses(), "centres": self._centres(), "models": self.models,
                "held": held, "X_TO": X_TO, "world_config": self.scenario.world, "tcp": self.world.tcp_pose(),
                "X": {n: self.world.pose(n) for n in self.episode.spec.objects}}

