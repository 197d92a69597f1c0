"""The agent's decision logic on scripted scenes (no simulator): its own code runs, with
perception, the placer and the arm stood in for. A blocked goal spot; unreachable grasps."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from tamp_rearr.config import scenario_from_dict
from tamp_rearr.graphs.sequencing import NextObject
from tamp_rearr.perception.heightmap import HeightmapGrid
from tamp_rearr.perception.segmentation import Segment, outline_centre
from tamp_rearr.policy import agent as agent_module
from tamp_rearr.policy.agent import MAX_OCCUPANT_PUSHES, SelectiveRearrangementAgent
from tamp_rearr.policy.heuristic_actions import Proposal
from tamp_rearr.policy.placer import PlaceDecision


def _segment(grid, index, x, y, color):
    mask = np.zeros(grid.shape, bool)
    r, c = grid.to_cell(x, y)
    mask[r - 8:r + 8, c - 8:c + 8] = True
    return Segment(index=index, mask=mask, area=int(mask.sum()), centroid=(float(r), float(c)), world_xy=(x, y),
                   max_height=0.06, mean_height=0.05, axes=(0.06, 0.06), angle=0.0,
                   color_hist=np.zeros(4), mean_color=color)


class ScriptedScene:
    """A target whose goal spot is covered by a non-target that no grasp can take and no push
    moves (stuck): the env side (observe, execute, holding, budget) and the perception side."""

    def __init__(self, grid, budget=40, unreachable_grasps=0, place_refusals=0):
        self.target = _segment(grid, 0, 0.40, -0.15, (200.0, 40.0, 40.0))
        self.occupant = _segment(grid, 1, 0.55, 0.10, (40.0, 40.0, 200.0))
        self.goal = _segment(grid, 0, 0.55, 0.10, (200.0, 40.0, 40.0))
        self.budget, self.log, self.holding = budget, [], False
        self.unreachable_grasps = unreachable_grasps  # the target's first grasps cannot be planned
        self.place_refusals = place_refusals  # the first placements at the goal cannot be planned
        self.observations = 0
        self.done = False  # the target is home: sequencing finds nothing left

    # env
    @property
    def budget_left(self):
        return self.budget - sum(1 for e in self.log if e[3])

    def goal_observation(self):
        return "goal image"

    def observe(self):
        self.observations += 1
        return "current image"

    def execute(self, action, decision):
        near_target = np.hypot(action.x - self.target.world_xy[0], action.y - self.target.world_xy[1]) < 0.05
        executed = True
        if action.kind == "GRASP":
            executed = not (near_target and self.unreachable_grasps > 0)
            self.unreachable_grasps -= near_target and not executed
            success = near_target and executed  # the occupant slips out of every grasp
            self.holding = success
        elif action.kind == "PLACE" and self.place_refusals > 0 and np.hypot(
                action.x - self.goal.world_xy[0], action.y - self.goal.world_xy[1]) < 0.02:
            self.place_refusals -= 1
            executed = success = False  # planning failed: still holding it
        else:  # PLACE / PUSH: done, but the occupant does not budge
            success = True
            self.done |= action.kind == "PLACE" and decision.get("why", "").startswith("goal spot free")
            self.holding = False
        self.log.append((action.kind, "target" if near_target else "occupant", decision.get("why"), executed,
                         self.observations))
        return SimpleNamespace(executed=executed, success=success, decision=decision)

    # perception
    def next_object(self, *args, **kwargs):
        return NextObject(chosen=None if self.done else 0, mask=self.target.mask,
                          current_segments=[self.target, self.occupant], goal_segments=[self.goal],
                          goal_of={0: 0}, scores={0: 0.9, 1: 0.5}, heightmap="heightmap")


class GraspThenPush:
    """Grasps at the segment's centre, one jaw yaw after another as grasps fail; pushes on demand."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        kind = "PUSH" if force == "PUSH" else "GRASP"
        return Proposal(kind, seg.world_xy[0], seg.world_xy[1], 0.03, 0.3 * history.grasp_failures,
                        "scripted"), {"proposal": kind}


def agent_in(monkeypatch, scene_class, selector, place_kind, place_xy=None, **scene_args):
    """The agent on a scripted scene: its sequencing and heightmaps stood in for by the
    scene, its action selector by `selector`, its placer by a fixed decision."""
    sc = scenario_from_dict({"name": "scripted", "policy": "agent"})
    scene = scene_class(HeightmapGrid.for_world(sc.world), **scene_args)
    monkeypatch.setattr(agent_module, "next_object", scene.next_object)
    monkeypatch.setattr(agent_module, "make_heightmap", lambda obs, g: SimpleNamespace(
        color=np.zeros((*g.shape, 3), np.uint8), height=np.zeros(g.shape, np.float32)))
    agent = SelectiveRearrangementAgent(sc, placer=object(), similarity=lambda a, b: 0.0)
    agent.actions = selector
    x, y = place_xy if place_xy is not None else scene.goal.world_xy
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        place_kind, x, y, 0.0, 0.9, 0.4 if place_kind == "BUFFER" else 0.0, np.zeros(1), np.zeros(1)))
    return agent, scene


def scripted_agent(monkeypatch, place_kind, **scene_args):
    return agent_in(monkeypatch, ScriptedScene, GraspThenPush(), place_kind, **scene_args)


def test_a_buffered_object_whose_goal_stays_blocked_is_not_carried_from_buffer_to_buffer(monkeypatch):
    # The placer finds the target's goal spot occupied (a swap): BUFFER, at the goal spot.
    agent, scene = scripted_agent(monkeypatch, "BUFFER")
    agent.run(scene)

    target_grasps = [e for e in scene.log if e[:2] == ("GRASP", "target")]
    occupant_pushes = [e for e in scene.log if e[:2] == ("PUSH", "occupant")]
    # First the occupant is tried (clear the goal spot first), to its attempt limit; then the
    # target goes to a buffer, once; the stuck occupant gets a few pushes; then the agent stops
    # instead of shuffling the target between buffers until the budget is gone.
    assert scene.log[0][1] == "occupant"
    assert len(target_grasps) == 1, scene.log
    assert len(occupant_pushes) == MAX_OCCUPANT_PUSHES, scene.log
    assert scene.budget_left > 0 and agent.stop_reason.startswith("gave up")
    # The record says what was given up, and why: the target waits, the occupant is spent.
    assert "goal:0 (waits for its goal spot)" in agent.stop_reason, agent.stop_reason
    assert f"({agent_module.MAX_ATTEMPTS_PER_OBJECT} attempts)" in agent.stop_reason, agent.stop_reason


class LongTargetScene(ScriptedScene):
    """The target a 20 cm bar; its goal spot's occupant lies under the bar's far end only."""

    def __init__(self, grid, **kwargs):
        super().__init__(grid, **kwargs)
        mask = np.zeros(grid.shape, bool)
        (r0, c0), (r1, c1) = grid.to_cell(0.30, -0.16), grid.to_cell(0.50, -0.14)
        mask[min(r0, r1):max(r0, r1) + 1, min(c0, c1):max(c0, c1) + 1] = True
        self.target = replace(self.target, mask=mask, area=int(mask.sum()), world_xy=(0.40, -0.15))
        self.occupant = _segment(grid, 1, 0.51, 0.10, (40.0, 40.0, 200.0))


class GraspOffMiddle(GraspThenPush):
    """Grasps 4 cm along -x of the segment's centre."""

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        p, why = super().decide(hm, net_hm, seg, history, force, protected)
        return replace(p, x=p.x - 0.04), why


def test_the_occupant_of_a_goal_spot_is_what_lies_under_the_held_objects_footprint_there(monkeypatch):
    # A bar held 4 cm off its middle, its goal spot (the TCP at (0.40, 0.10)) taken under its far
    # end, 11 cm from the TCP: the occupant is cleared first. Looked for about the TCP alone, it
    # went unfound (as an orange on a rim-held bowl's goal spot did: Table 3, 20 objects, no
    # sequencing, episode 4 at 835c076), and the bar was carried to a buffer.
    agent, scene = agent_in(monkeypatch, LongTargetScene, GraspOffMiddle(), "BUFFER", place_xy=(0.40, 0.10), budget=6)
    agent.run(scene)
    assert scene.log[0][:2] == ("GRASP", "occupant"), scene.log


def test_an_agent_given_the_memory_logged_with_a_step_goes_on_from_there_as_the_first_one_did(monkeypatch):
    # `tamp-rearr from-step` hands the agent the memory each step of the log carries: with it,
    # the agent knows the target sits in a buffer and what it already spent on the occupant.
    from tamp_rearr.policy.agent_memory import memory_from_json

    agent, scene = scripted_agent(monkeypatch, "BUFFER")
    memories, execute = [], scene.execute

    def execute_and_log_memory(action, decision):
        memories.append(agent.memory_before_step)
        return execute(action, decision)

    scene.execute = execute_and_log_memory
    agent.run(scene)
    buffered = next(i for i, e in enumerate(scene.log) if e[0] == "PLACE" and e[1] == "target" and e[3])
    k = buffered + 1  # the hand is empty, the target in its buffer
    assert memory_from_json(memories[k])[0].buffered == {"goal:0"}
    assert k < len(scene.log) - 1, scene.log  # something is left to go on with

    def go_on(memory):
        again, scene_again = scripted_agent(monkeypatch, "BUFFER")
        scene_again.log = list(scene.log[:k])  # the budget spent so far
        again.resume_memory = memory
        again.run(scene_again)
        return [e[:4] for e in scene_again.log[k:]], again.stop_reason

    assert go_on(memories[k]) == ([e[:4] for e in scene.log[k:]], agent.stop_reason)
    assert go_on(None)[0] != [e[:4] for e in scene.log[k:]]  # a fresh memory goes another way


def test_an_unreachable_grasp_gives_way_to_the_next_proposal_in_the_same_decision(monkeypatch):
    agent, scene = scripted_agent(monkeypatch, "PLACE", unreachable_grasps=2)
    agent.run(scene)
    grasps = [e for e in scene.log if e[0] == "GRASP"]
    # Two plans failed before anything moved; the third proposal (another jaw yaw) was executed,
    # all on the first image, and the failed plans cost no budgeted action.
    assert [e[3] for e in grasps] == [False, False, True]
    assert {e[4] for e in grasps} == {1}
    assert [e[0] for e in scene.log if e[3]] == ["GRASP", "PLACE"]
    assert agent.stop_reason.startswith("done")


def test_a_place_that_would_leave_the_centre_off_the_matched_goal_is_moved_onto_it():
    from tamp_rearr.policy.agent import _agree_with_goal

    grid = HeightmapGrid.for_world(scenario_from_dict({"name": "x"}).world)
    tool = _segment(grid, 0, 0.50, 0.00, (200.0, 40.0, 40.0))  # centre; grasped 6 cm from it
    grasp = SimpleNamespace(x=0.56, y=0.0)
    goal = _segment(grid, 0, 0.40, 0.10, (200.0, 40.0, 40.0))
    # The placer sends the grasp point to (0.34, 0.10), the tool turned by pi: its centre
    # would land at (0.40, 0.10), on the goal's centre. Left alone.
    good = PlaceDecision("PLACE", 0.34, 0.10, np.pi, 0.9, 0.0, np.zeros(1), np.zeros(1))
    assert _agree_with_goal(good, tool, grasp, goal) is good
    # Matched end for end (the grasp point sent to the goal's other end, turn 0): the centre
    # would land 12 cm off; moved so it lands on it, the turn kept.
    flipped = PlaceDecision("PLACE", 0.34, 0.10, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1))
    fixed = _agree_with_goal(flipped, tool, grasp, goal)
    centre = np.array([fixed.x, fixed.y]) + (np.array(tool.world_xy) - (grasp.x, grasp.y))
    assert np.allclose(centre, goal.world_xy, atol=1e-3) and fixed.rotation == 0.0
    assert fixed.summary()["centre_correction_m"] == pytest.approx(0.12, abs=0.005)
    # Bins and buffers are not the goal's business.
    binned = PlaceDecision("BIN", 0.46, 0.10, 0.0, 0.1, 0.0, np.zeros(1), np.zeros(1))
    assert _agree_with_goal(binned, tool, grasp, goal) is binned


def test_a_tool_the_placer_matched_end_for_end_is_turned_the_way_its_goal_mask_says():
    from tamp_rearr.policy.agent import _agree_with_goal
    from tests.test_registration import tool

    grid = HeightmapGrid.for_world(scenario_from_dict({"name": "x"}).world)

    def seg_of(mask):
        rows, cols = np.nonzero(mask)
        x, y = grid.to_world(rows.mean(), cols.mean())
        return SimpleNamespace(mask=mask, world_xy=(float(x), float(y)))

    current = seg_of(tool(grid.shape, 60, 60, 0.0))
    goal = seg_of(tool(grid.shape, 150, 120, 1.0))
    grasp = SimpleNamespace(x=current.world_xy[0] + 0.01, y=current.world_xy[1])
    # The placer's turn is off by pi (its place keeps the centre on the goal's, so only the
    # mask can tell).
    wrong = 1.0 + np.pi
    c, s = np.cos(wrong), np.sin(wrong)
    off = np.subtract(current.world_xy, (grasp.x, grasp.y))
    x, y = np.asarray(goal.world_xy) - (c * off[0] - s * off[1], s * off[0] + c * off[1])
    place = PlaceDecision("PLACE", float(x), float(y), wrong, 0.9, 0.0, np.zeros(1), np.zeros(1))
    fixed = _agree_with_goal(place, current, grasp, goal)
    assert abs((fixed.rotation - 1.0 + np.pi) % (2 * np.pi) - np.pi) < np.radians(6)
    c, s = np.cos(fixed.rotation), np.sin(fixed.rotation)
    centre = np.array([fixed.x, fixed.y]) + (c * off[0] - s * off[1], s * off[0] + c * off[1])
    assert np.hypot(*(centre - goal.world_xy)) < 0.003
    assert "turn_from_registration_iou" in fixed.summary()


def test_the_step_budget_counts_executed_actions_and_caps_failed_plans():
    from tamp_rearr.sim.env import FAILED_PLANS_PER_ACTION, budget_left

    step = lambda executed: SimpleNamespace(executed=executed)  # noqa: E731
    assert budget_left([step(True)] * 3 + [step(False)] * 5, 10) == 7
    assert budget_left([step(False)] * (FAILED_PLANS_PER_ACTION * 10), 10) == 0


def test_an_object_with_its_goal_taken_and_no_free_buffer_spot_is_not_picked_up_only_to_be_put_back(monkeypatch):
    agent, scene = scripted_agent(monkeypatch, "BUFFER")
    scene.occupant = _segment(HeightmapGrid.for_world(agent.scenario.world), 1, 0.30, 0.25, (40.0, 40.0, 200.0))
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, **kw: None)  # the table is full
    agent.run(scene)
    assert not [e for e in scene.log if e[:2] == ("GRASP", "target")], scene.log
    assert agent.stop_reason.startswith("gave up")


def test_a_goal_placement_that_cannot_be_planned_is_tried_turned_before_the_object_goes_back(monkeypatch):
    # In a benchmark episode the hand's body met a tall neighbour at the goal's yaw, the
    # strawberry went back to its pick-up spot, and the agent repeated that until the budget
    # was gone; 20 degrees off, the same spot was reachable.
    agent, scene = scripted_agent(monkeypatch, "PLACE", place_refusals=2)
    agent.run(scene)
    places = [e for e in scene.log if e[0] == "PLACE"]
    assert [e[3] for e in places] == [False, False, True], scene.log
    assert places[-1][2] == "goal spot free, but not reachable at the goal's yaw: place it turned"
    assert scene.done and len([e for e in scene.log if e[0] == "GRASP"]) == 1


class StillImages:
    """The env's images for a scripted scene, which perception does not look at."""

    def goal_observation(self):
        return "goal image"

    def observe(self):
        return "current image"


class BlockedThenFree(StillImages):
    """Two non-targets: the sequenced one has no grasp the arm can plan (neighbours in the way),
    the next in the sequencer's order has."""

    def __init__(self, grid):
        self.blocked = _segment(grid, 0, 0.40, -0.15, (40.0, 200.0, 40.0))
        self.free = _segment(grid, 1, 0.55, 0.10, (40.0, 40.0, 200.0))
        self.log, self.holding, self.cleared = [], False, False

    @property
    def budget_left(self):
        return 30 - sum(1 for e in self.log if e[2])

    def execute(self, action, decision):
        on_blocked = np.hypot(action.x - self.blocked.world_xy[0], action.y - self.blocked.world_xy[1]) < 0.05
        executed = not (action.kind == "GRASP" and on_blocked)
        if action.kind == "GRASP" and executed:
            self.holding = True
        elif action.kind == "DISCARD":
            self.holding, self.cleared = False, True
        self.log.append((action.kind, "blocked" if on_blocked else "free", executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)

    def next_object(self, *args, **kwargs):
        segments = [self.blocked] if self.cleared else [self.blocked, self.free]
        return NextObject(chosen=None if self.cleared else 0, mask=self.blocked.mask, current_segments=segments,
                          goal_segments=[], goal_of={}, scores={0: 0.9, 1: 0.5}, heightmap="heightmap")


class GraspsThenPushes:
    """Like the heuristic: grasps first, a push once two grasps of the object failed to plan."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        kind = "PUSH" if force == "PUSH" or history.plan_failures >= 2 else "GRASP"
        return Proposal(kind, seg.world_xy[0], seg.world_xy[1], 0.03, 0.3 * history.plan_failures,
                        "scripted"), {"proposal": kind}


def test_an_object_no_grasp_can_reach_gives_way_to_the_next_one_before_it_is_pushed(monkeypatch):
    agent, scene = agent_in(monkeypatch, BlockedThenFree, GraspsThenPushes(), "BIN", place_xy=(0.0, 0.0))
    agent.run(scene)
    # Two grasps of the sequenced object fail to plan; instead of pushing it, the agent takes
    # the next object in order to the bin.
    assert scene.log == [("GRASP", "blocked", False), ("GRASP", "blocked", False), ("GRASP", "free", True),
                         ("DISCARD", "free", True)], scene.log


class FreedByItsNeighbour(BlockedThenFree):
    """The sequenced object's grasps cannot be planned while its neighbour stands beside it;
    once the neighbour beside it is in the bin they can."""

    def __init__(self, grid):
        super().__init__(grid)
        self.free = _segment(grid, 1, 0.48, -0.10, (40.0, 40.0, 200.0))

    def execute(self, action, decision):
        on_blocked = np.hypot(action.x - self.blocked.world_xy[0], action.y - self.blocked.world_xy[1]) < 0.05
        executed = not (action.kind == "GRASP" and on_blocked and not self.cleared)
        if action.kind == "GRASP" and executed:
            self.holding, self.lifted = True, "blocked" if on_blocked else "free"
        elif action.kind == "DISCARD":
            self.holding = False
            self.cleared |= self.lifted == "free"
            self.done = self.lifted == "blocked"
        self.log.append((action.kind, "blocked" if on_blocked or getattr(self, "lifted", "") == "blocked"
                         and action.kind == "DISCARD" else "free", executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)

    def next_object(self, *args, **kwargs):
        if getattr(self, "done", False):
            return NextObject(chosen=None, mask=self.blocked.mask, current_segments=[], goal_segments=[],
                              goal_of={}, scores={}, heightmap="heightmap")
        segments = [self.blocked] if self.cleared else [self.blocked, self.free]
        return NextObject(chosen=0, mask=self.blocked.mask, current_segments=segments, goal_segments=[],
                          goal_of={}, scores={i: 0.9 - 0.4 * i for i in range(len(segments))}, heightmap="heightmap")


def test_grasps_that_could_not_be_planned_are_tried_again_once_the_scene_has_changed(monkeypatch):
    # A flat screwdriver's five grasps failed to plan among its neighbours; once they had gone,
    # the agent only tried pushes on it (all refused) and left it on the table. A grasp that
    # failed to plan in a scene that has since changed gets its chance again.
    agent, scene = agent_in(monkeypatch, FreedByItsNeighbour, GraspsThenPushes(), "BIN", place_xy=(0.0, 0.0))
    agent.run(scene)
    assert scene.log == [("GRASP", "blocked", False), ("GRASP", "blocked", False), ("GRASP", "free", True),
                         ("DISCARD", "free", True), ("GRASP", "blocked", True), ("DISCARD", "blocked", True)], \
        scene.log
    assert agent.stop_reason.startswith("done")


def test_an_object_whose_goal_spot_holder_waits_for_its_own_spot_is_not_redirected_to_it_for_ever(monkeypatch):
    # A swap with no free buffer spot: the target's goal spot is held by an object that itself
    # can only wait (its plan would put it straight back). The agent used to redirect to that
    # occupant, defer it, and redirect again, without ever logging a step: a 3-7-object swap
    # episode went round that until the benchmark was killed.
    agent, scene = scripted_agent(monkeypatch, "BUFFER")
    monkeypatch.setattr(agent, "_held_plan", lambda place, grasp, net_hm, seg, **kw: [("RETURN", None)])
    agent.run(scene)
    assert agent.stop_reason.startswith("gave up: every object left"), agent.stop_reason
    assert scene.log == []  # nothing could be done, and nothing was


def test_decisions_that_go_round_without_acting_end_the_episode(monkeypatch):
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    monkeypatch.setattr(agent, "_act", lambda env, obs, nxt, memory: None)  # never acts, never gives up
    agent.run(scene)
    assert agent.stop_reason.startswith("gave up: the decisions went round")


class PushesOnly:
    """Pushes every object (a blocked one's pushes cannot be planned while its neighbour stands);
    grasps the free neighbour."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        kind = "GRASP" if seg.index == 1 and force != "PUSH" else "PUSH"
        return Proposal(kind, seg.world_xy[0], seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": kind}


class PushedFreeOnceItsNeighbourIsGone(FreedByItsNeighbour):
    """The sequenced object's pushes cannot be planned until its neighbour is in the bin; then
    one push does what was needed (the scene is done)."""

    def execute(self, action, decision):
        on_blocked = np.hypot(action.x - self.blocked.world_xy[0], action.y - self.blocked.world_xy[1]) < 0.05
        if action.kind == "PUSH" and on_blocked:
            executed = self.cleared
            self.done = executed
            self.log.append(("PUSH", "blocked", executed))
            return SimpleNamespace(executed=executed, success=executed, decision=decision)
        return super().execute(action, decision)


def test_attempts_that_could_not_be_planned_do_not_use_up_an_objects_share(monkeypatch):
    # A large marker and a foam brick spent their six attempts on pushes and grasps that the
    # hand could not plan among their neighbours; when the neighbours had gone, the agent gave
    # up with both still on the table (16-20 objects, selective episode 1). Once the scene
    # changes near such an object, the attempts that moved nothing are given back.
    monkeypatch.setattr(agent_module, "MAX_ATTEMPTS_PER_OBJECT", 2)
    agent, scene = agent_in(monkeypatch, PushedFreeOnceItsNeighbourIsGone, PushesOnly(), "BIN", place_xy=(0.0, 0.0))
    agent.run(scene)
    assert scene.log == [("PUSH", "blocked", False), ("PUSH", "blocked", False), ("GRASP", "free", True),
                         ("DISCARD", "free", True), ("PUSH", "blocked", True)], scene.log
    assert agent.stop_reason.startswith("done"), agent.stop_reason


class SlipsOutOfEveryGrasp(StillImages):
    """One non-target that each push moves a little and no grasp holds."""

    def __init__(self, grid):
        self.box = _segment(grid, 0, 0.45, 0.0, (40.0, 200.0, 40.0))
        self.log, self.holding = [], False

    @property
    def budget_left(self):
        return 30 - len(self.log)

    def execute(self, action, decision):
        self.log.append(action.kind)
        return SimpleNamespace(executed=True, success=action.kind == "PUSH", decision=decision)

    def next_object(self, *args, **kwargs):
        return NextObject(chosen=0, mask=self.box.mask, current_segments=[self.box], goal_segments=[], goal_of={},
                          scores={0: 0.9}, heightmap="heightmap")


class PushesAsTheQMapsRateThem:
    """Pushes, as the Q-maps would, until the object's history says two pushes went unanswered
    by a grasp (`QMapActions`' rule, which reads the count the agent keeps)."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        from tamp_rearr.policy.action_selection import MAX_PUSHES_BEFORE_GRASP

        kind = "GRASP" if force != "PUSH" and history.pushes_since_grasp >= MAX_PUSHES_BEFORE_GRASP else "PUSH"
        return Proposal(kind, seg.world_xy[0], seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": kind}


def test_the_agent_counts_an_objects_pushes_since_a_grasp_of_it_last_went_down(monkeypatch):
    # The count the Q-map selector turns to a grasp on: executed pushes add to it, a grasp that
    # went down (held or not) starts it again.
    agent, scene = agent_in(monkeypatch, SlipsOutOfEveryGrasp, PushesAsTheQMapsRateThem(), "BIN",
                            place_xy=(0.0, 0.0))
    agent.run(scene)
    assert scene.log == ["PUSH", "PUSH", "GRASP", "PUSH", "PUSH", "GRASP"], scene.log
    assert agent.stop_reason.startswith("gave up"), agent.stop_reason


def test_the_goal_matching_is_told_where_the_agent_placed_a_goal_object(monkeypatch):
    # A potted meat can placed turned looked different enough to lose its goal object and went
    # to the bin as "not in the goal": the agent now tells the matching where it put it.
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    seen = []

    def next_object(*args, **kwargs):
        seen.append((scene.holding, dict(kwargs.get("remembered") or {})))
        return ScriptedScene.next_object(scene)

    monkeypatch.setattr(agent_module, "next_object", next_object)
    agent.run(scene)
    grid = agent.grid
    assert [e[0] for e in scene.log if e[3]] == ["GRASP", "PLACE"]
    first, after_place = seen[0][1], seen[-1][1]
    assert first == {}  # nothing known before the first look
    # Where the hand let it go (the goal spot), not where it was seen before the grasp.
    assert after_place == {0: tuple(int(v) for v in grid.to_cell(*scene.goal.world_xy))}


@pytest.mark.parametrize("waits", ["deferred", "crowded_waits"])
def test_a_buffered_object_stays_put_while_the_occupant_of_its_goal_spot_waits_for_its_own(monkeypatch, waits):
    # 3-7 objects, swap episode 2: a buffered cup whose goal spot was held by a target that was
    # itself waiting was picked up and put back in the same buffer spot three times in a row.
    # Table 3, 20 objects, no sequencing, episode 9 at 835c076: the same, five times, with the
    # occupant set aside from its own crowded goal and waiting for a change there; the buffered
    # object's attempts ran out and it was given up.
    from tamp_rearr.policy.agent import AgentMemory

    agent, scene = scripted_agent(monkeypatch, "BUFFER")
    agent.trace, agent._moved, agent._sites, agent._site_keys, agent._scene_changes = [], {}, [], [], 0
    memory = AgentMemory()
    occupant_key = agent._key(scene.occupant, None)
    memory.buffered.add("goal:0")
    getattr(memory, waits).add(occupant_key)
    assert agent._act(scene, "current image", scene.next_object(), memory) is None
    assert scene.log == []  # neither grasped nor pushed
    assert "goal:0" in memory.deferred  # it waits too, until some action changes the scene


@pytest.mark.parametrize("crowded_before, occupant_there, first", [
    (False, True, "target"), (True, True, "occupant"), (True, False, "target")],
    ids=["first placement", "refused before", "refused before, no segment there"])
def test_a_goal_spot_partly_on_something_where_placements_were_refused_before_is_cleared_first(
        monkeypatch, crowded_before, occupant_there, first):
    # Table 3, 20 objects, no sequencing, episode 4 at 835c076: a rim-held bowl with 14 % of its
    # footprint on an orange at its goal (under the placer's 15 %) was refused there 40 times
    # and put back each time; the orange was never cleared. With no segment there to clear, the
    # object is placed as before (buffered, it would wait for an occupant that is not there).
    from tamp_rearr.policy.agent import AgentMemory
    from tamp_rearr.policy.agent_memory import memory_to_json

    agent, scene = scripted_agent(monkeypatch, "PLACE", budget=2)
    if not occupant_there:
        scene.occupant = _segment(agent.grid, 1, 0.30, 0.25, (40.0, 40.0, 200.0))
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "PLACE", *scene.goal.world_xy, 0.0, 0.9, 0.10, np.zeros(1), np.zeros(1)))
    memory = AgentMemory()
    if crowded_before:  # set aside once from its goal, its placements there refused for a neighbour
        memory.crowded_out["goal:0"] = (1, scene.goal.world_xy, 0)
    agent.resume_memory = memory_to_json(memory, sites=[], site_keys=[], scene_changes=0, moved={}, idle=0)
    agent.run(scene)
    assert scene.log[0][:2] == ("GRASP", first), scene.log
    if first == "target":  # and then to its goal
        assert (scene.log[1][0], scene.log[1][2]) == ("PLACE", "goal spot free: place it"), scene.log


def test_the_agent_does_not_call_it_done_while_a_goal_object_is_nowhere_to_be_seen():
    # 3-7 selective episode 6: a strawberry rolled out of the camera's view during its
    # placement; with nothing left to move, the agent said "done: every goal object matched".
    from tamp_rearr.policy.agent import _nothing_left

    grid = HeightmapGrid.for_world(scenario_from_dict({"name": "x"}).world)
    box = _segment(grid, 0, 0.40, 0.10, (200.0, 40.0, 40.0))
    goals = [_segment(grid, 0, 0.40, 0.10, (200.0, 40.0, 40.0)), _segment(grid, 1, 0.55, -0.10, (40.0, 40.0, 200.0))]
    gone = NextObject(chosen=None, mask=None, current_segments=[box], goal_segments=goals, goal_of={0: 0})
    assert _nothing_left(gone).startswith("stopped") and "[1]" in _nothing_left(gone)
    home = NextObject(chosen=None, mask=None, current_segments=[box, goals[1]], goal_segments=goals,
                      goal_of={0: 0, 1: 1})
    assert _nothing_left(home).startswith("done")


class RecordingPushes(GraspThenPush):
    """Pushes every object, noting the cells it was told to keep out of."""

    def __init__(self):
        self.protected = []

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        self.protected.append(protected)
        return super().decide(hm, net_hm, seg, history, force="PUSH")


def test_pushes_are_told_which_objects_are_at_their_goal(monkeypatch):
    # The cells of every segment the matching finds at its goal go to the action selector,
    # which keeps pushes out of them; those of the pushed object itself and of objects not yet
    # home do not.
    selector = RecordingPushes()
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    agent.actions = selector
    grid = HeightmapGrid.for_world(agent.scenario.world)
    home = _segment(grid, 2, 0.40, 0.15, (40.0, 200.0, 40.0))
    monkeypatch.setattr(scene, "next_object", lambda *a, **k: NextObject(
        chosen=0, mask=scene.target.mask, current_segments=[scene.target, scene.occupant, home],
        goal_segments=[scene.goal], goal_of={0: 0, 1: None, 2: 1}, scores={0: 0.9, 1: 0.5},
        heightmap="heightmap", at_goal={2}))
    monkeypatch.setattr(agent_module, "next_object", scene.next_object)
    agent.trace, agent._moved, agent._sites, agent._site_keys, agent._scene_changes = [], {}, [], [], 0
    from tamp_rearr.policy.agent import AgentMemory

    agent._act(scene, "current image", scene.next_object(), AgentMemory())
    assert scene.log and scene.log[0][0] == "PUSH"
    assert selector.protected and all(p is not None and np.array_equal(p, home.mask) for p in selector.protected)


def test_placements_at_the_goal_may_move_aside_a_centimetre_and_others_further():
    # A bowl that slid in the jaw did not fit back where it was picked up (Table 3, 20 objects,
    # accessibility episode 9 at 1baf4ae): setting aside, putting back and setting down may move
    # up to 1.5 cm in the motion layer. A cup whose goal spot lay beside a plum's was refused
    # there 32 times once the plum stood 0.7 cm off its goal (Table 3, 10 objects, unsequenced,
    # episode 5 at 835c076): a goal placement may move too, but only so far that it stays well
    # within the sequencing's at-goal tolerance.
    from tamp_rearr.graphs.sequencing import AT_GOAL_TOLERANCE
    from tamp_rearr.policy.agent import GOAL_PLACE_SLACK, SET_ASIDE_SLACK

    grasp = Proposal("GRASP", 0.5, 0.0, 0.03, 0.2, "minor axis")
    slack = {kind: SelectiveRearrangementAgent._concrete(kind, ("place", 0.4, 0.1, 0.2), grasp, 0.2)[0].slack
             for kind in ("PLACE", "PLACE_TURNED", "BUFFER", "RETURN", "SET_DOWN")}
    assert slack == {"PLACE": GOAL_PLACE_SLACK, "PLACE_TURNED": GOAL_PLACE_SLACK, "BUFFER": SET_ASIDE_SLACK,
                     "RETURN": SET_ASIDE_SLACK, "SET_DOWN": SET_ASIDE_SLACK}
    assert 0.003 <= GOAL_PLACE_SLACK <= AT_GOAL_TOLERANCE / 2
    assert GOAL_PLACE_SLACK < SET_ASIDE_SLACK <= 0.02


def test_pushes_keep_out_of_a_neighbour_standing_tall_for_its_width(monkeypatch):
    # An object pushed into a sugar box standing on its side tips it over (Table 3, 20 objects,
    # episode 10 at 1baf4ae): its cells go to the selector with those of objects at their goal.
    # A can, wider for its height, does not.
    selector = RecordingPushes()
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    agent.actions = selector
    grid = HeightmapGrid.for_world(agent.scenario.world)
    box = replace(_segment(grid, 2, 0.40, 0.15, (240.0, 240.0, 190.0)), max_height=0.089, narrowest=0.038)
    can = replace(_segment(grid, 3, 0.30, -0.20, (40.0, 60.0, 150.0)), max_height=0.0815, narrowest=0.050)
    monkeypatch.setattr(scene, "next_object", lambda *a, **k: NextObject(
        chosen=0, mask=scene.target.mask, current_segments=[scene.target, scene.occupant, box, can],
        goal_segments=[scene.goal], goal_of={0: 0, 1: None, 2: None, 3: None}, scores={0: 0.9, 1: 0.5},
        heightmap="heightmap"))
    monkeypatch.setattr(agent_module, "next_object", scene.next_object)
    agent.trace, agent._moved, agent._sites, agent._site_keys, agent._scene_changes = [], {}, [], [], 0
    from tamp_rearr.policy.agent import AgentMemory

    agent._act(scene, "current image", scene.next_object(), AgentMemory())
    assert scene.log and scene.log[0][0] == "PUSH"
    assert selector.protected and all(p is not None and np.array_equal(p, box.mask) for p in selector.protected)


def test_an_object_with_no_path_to_the_bin_is_set_down_in_free_space_or_put_back_not_let_go_in_the_air(monkeypatch):
    # 16-20 selective episode 2: a sugar box held near its end had no collision-free path to the
    # bin; the jaw opened at the lift height, and the box fell over, wider than the jaw. Put back
    # where it was picked up, the same box later met its neighbours on the way down.
    agent, scene = scripted_agent(monkeypatch, "BIN")
    grasp = Proposal("GRASP", 0.45, 0.1, 0.05, 0.3, "scripted")
    to_bin = PlaceDecision("BIN", 0.0, 0.0, 0.0, 0.2, 0.0, np.zeros(1), np.zeros(1))
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, **kw: (0.3, -0.1))
    plan = agent._held_plan(to_bin, grasp, None, scene.target)
    assert [kind for kind, _ in plan] == ["DISCARD", "SET_DOWN", "RETURN"]
    assert plan[1][1] == ("place", 0.3, -0.1, 0.3)  # free table space, at the grasp's yaw
    assert plan[2][1] == ("place", 0.45, 0.1, 0.3)  # else where it was picked up
    assert "set it down" in agent._concrete(*plan[1], grasp, 0.3)[1]
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, **kw: None)
    assert [kind for kind, _ in agent._held_plan(to_bin, grasp, None, scene.target)] == ["DISCARD", "RETURN"]
    home = PlaceDecision("PLACE", 0.5, 0.0, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1))
    assert [kind for kind, _ in agent._held_plan(home, grasp, None, scene.target)][-3:] == \
        ["RETURN", "PUT_BACK", "DISCARD"]


def test_a_goal_object_is_binned_only_after_other_buffer_spots_and_turns_were_refused(monkeypatch):
    # Table 3, 20 objects, position graph, episode 1 at 3733d4c: a Phillips screwdriver, a
    # target, had its goal (at every turn), its one buffer spot and its pick-up spot refused by
    # the planner, and went to the bin.
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    grasp = Proposal("GRASP", 0.45, 0.1, 0.05, 0.3, "scripted")
    home = PlaceDecision("PLACE", 0.5, 0.0, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1))
    free = [(0.3, -0.1), (0.32, -0.12), (0.3, 0.15), (0.6, -0.2)]  # the second is too near the first

    def spot(net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=None):
        return next((c for c in free if all(np.hypot(c[0] - x, c[1] - y) >= r for x, y, r in avoid)), None)

    monkeypatch.setattr(agent, "_buffer_spot", spot)
    plan = agent._held_plan(home, grasp, None, scene.target)
    assert [kind for kind, _ in plan][-6:] == ["BUFFER", "RETURN", "BUFFER", "BUFFER", "PUT_BACK", "DISCARD"]
    assert plan[-6][1] == ("place", 0.3, -0.1, 0.3)
    assert plan[-4][1] == pytest.approx(("place", 0.3, 0.15, 0.3 + np.pi / 2))  # elsewhere, turned a quarter
    assert plan[-3][1] == pytest.approx(("place", 0.6, -0.2, 0.3 + np.pi))  # and end for end
    # Last, put back touching the neighbours it stood against (Table 3, 20 objects, position
    # graph, episode 12 at 1baf4ae: a bowl wedged between two boxes, put back 0.1-0.4 mm into
    # one or the other, was binned).
    assert plan[-2][1] == plan[-5][1] == ("place", 0.45, 0.1, 0.3)
    touching, why, _ = agent._concrete(*plan[-2], grasp, grasp.theta)
    assert touching.disturb and "touching" in why and not agent._concrete(*plan[-5], grasp, grasp.theta)[0].disturb
    # An object on its way to the bin gets no more than before.
    to_bin = PlaceDecision("BIN", 0.0, 0.0, 0.0, 0.2, 0.0, np.zeros(1), np.zeros(1))
    assert [kind for kind, _ in agent._held_plan(to_bin, grasp, None, scene.target)] == ["DISCARD", "SET_DOWN", "RETURN"]


def test_a_goal_object_with_no_spot_free_as_it_lies_is_set_aside_turned_before_it_goes_back(monkeypatch):
    # Table 3, 20 objects, position graph, episode 6 at 1baf4ae: a banana's goal, every turn of
    # it and its pick-up spot were refused; no buffer spot fitted its outline as it lay, and it
    # went to the bin. Turned end for end, its curved outline fitted one.
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    grasp = Proposal("GRASP", 0.45, 0.1, 0.05, 0.3, "scripted")
    home = PlaceDecision("PLACE", 0.5, 0.0, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1))

    def spot(net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=None):
        fits = np.isclose(turn, np.pi) and all(np.hypot(0.4 - x, -0.2 - y) >= r for x, y, r in avoid)
        return (0.4, -0.2) if fits else None

    monkeypatch.setattr(agent, "_buffer_spot", spot)
    plan = agent._held_plan(home, grasp, None, scene.target)
    assert [kind for kind, _ in plan][-4:] == ["BUFFER", "RETURN", "PUT_BACK", "DISCARD"]
    assert plan[-4][1] == pytest.approx(("place", 0.4, -0.2, 0.3 + np.pi))  # set aside end for end


def test_a_goal_object_set_aside_turned_is_set_aside_as_it_lies_before_it_goes_back(monkeypatch):
    # Table 3, 20 objects, no graph, episode 8 at 1baf4ae: a flat screwdriver was carried to a
    # buffer spot at its goal's turn, where the hand's yaw was beyond the joint limits, and put
    # back, four times over. As it lies, the hand keeps the yaw it picked the object up with.
    agent, scene = scripted_agent(monkeypatch, "BUFFER")
    grasp = Proposal("GRASP", 0.45, 0.1, 0.05, 0.3, "scripted")
    spots = {1.2: (0.3, -0.1), 1.2 + np.pi: (0.31, -0.1)}  # any other turn: (0.32, -0.12)
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=None: next(
        (xy for t, xy in spots.items() if np.isclose(t, turn)), (0.32, -0.12)))
    turned = PlaceDecision("BUFFER", 0.5, 0.0, 1.2, 0.9, 0.4, np.zeros(1), np.zeros(1))
    plan = agent._held_plan(turned, grasp, None, scene.target)
    assert [kind for kind, _ in plan][:4] == ["BUFFER", "BUFFER", "BUFFER", "RETURN"]
    assert plan[0][1] == pytest.approx(("place", 0.3, -0.1, 0.3 + 1.2))
    assert plan[1][1] == pytest.approx(("place", 0.32, -0.12, 0.3))  # the grasp's own yaw
    assert plan[2][1] == pytest.approx(("place", 0.31, -0.1, 0.3 + 1.2 + np.pi))  # the wrist the other way
    level = PlaceDecision("BUFFER", 0.5, 0.0, 0.02, 0.9, 0.4, np.zeros(1), np.zeros(1))  # as good as unturned
    assert [kind for kind, _ in agent._held_plan(level, grasp, None, scene.target)][:2] == ["BUFFER", "RETURN"]


class RefusesOneBufferSpot(ScriptedScene):
    """The target's goal is held by the stuck occupant; the planner refuses every placement at
    one buffer spot (the hand's yaw there beyond the joint limits)."""

    refused = (0.30, -0.30)

    def __init__(self, grid, **kw):
        super().__init__(grid, **kw)
        self.places = []

    def execute(self, action, decision):
        if action.kind == "PLACE":
            self.places.append((round(action.x, 3), round(action.y, 3)))
            if np.hypot(action.x - self.refused[0], action.y - self.refused[1]) < 0.01:
                self.log.append((action.kind, "target", decision.get("why"), False, self.observations))
                return SimpleNamespace(executed=False, success=False, decision=decision,
                                       reason="place pose beyond the joint limits")
        return super().execute(action, decision)


def test_a_buffer_spot_the_planner_refused_is_not_chosen_again_for_the_same_object(monkeypatch):
    # The same episode: with nothing remembered, each decision found the same buffer spot first.
    agent, scene = agent_in(monkeypatch, RefusesOneBufferSpot, GraspThenPush(), "BUFFER")
    free = [RefusesOneBufferSpot.refused, (0.30, 0.25), (0.62, -0.28)]

    def spot(net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=None):
        return next((c for c in free if all(np.hypot(c[0] - x, c[1] - y) >= r for x, y, r in avoid)), None)

    monkeypatch.setattr(agent, "_buffer_spot", spot)
    agent.run(scene)
    assert scene.places.count(RefusesOneBufferSpot.refused) == 1, scene.places
    assert (0.30, 0.25) in scene.places, scene.places  # set aside elsewhere instead


def test_a_goal_placement_turned_to_dodge_a_limit_keeps_the_objects_centre_on_the_spot(monkeypatch):
    # 16-20 selective episode 4 at dc228ca: a gelatin box held 3-4 cm off its centre, placed
    # turned by 45 degrees about the grasp point, landed 5.4 cm from its goal.
    from tamp_rearr.policy.agent import PLACE_TURNS_DEG

    agent, scene = scripted_agent(monkeypatch, "PLACE")
    seg = scene.target
    cx, cy = seg.world_xy
    grasp = Proposal("GRASP", cx + 0.04, cy, 0.05, 0.3, "scripted")  # 4 cm off the centre
    home = PlaceDecision("PLACE", 0.5, 0.1, 0.6, 0.9, 0.0, np.zeros(1), np.zeros(1))
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, **kw: None)
    plan = agent._held_plan(home, grasp, None, seg)
    turned = [then for kind, then in plan if kind == "PLACE_TURNED"]
    assert len(turned) == len(PLACE_TURNS_DEG)

    def centre(then):  # where the object's centre lands: the TCP plus the in-hand offset, turned
        _, x, y, jaw = then
        a = jaw - grasp.theta
        off = (cx - grasp.x, cy - grasp.y)
        return np.array([x + np.cos(a) * off[0] - np.sin(a) * off[1], y + np.sin(a) * off[0] + np.cos(a) * off[1]])

    assert plan[0][0] == "PLACE" and plan[0][1][1:3] == (0.5, 0.1)
    for then in turned:
        assert np.linalg.norm(centre(then) - centre(plan[0][1])) < 1e-9
    assert max(np.hypot(then[1] - 0.5, then[2] - 0.1) for then in turned) > 0.05  # the hand moves instead
    # One of them is the object end for end: the wrist on its other branch, the hand 8 cm over.
    flipped = [then for then in turned if abs(np.cos(then[3] - grasp.theta - home.rotation) + 1) < 1e-9]
    assert len(flipped) == 1 and np.hypot(flipped[0][1] - 0.5, flipped[0][2] - 0.1) == pytest.approx(0.08)


def _bar(grid, index, x, y, color, half_length=0.10, half_width=0.012):
    """A segment shaped like a flat tool lying along world x, centred at (x, y)."""
    seg = _segment(grid, index, x, y, color)
    mask = np.zeros(grid.shape, bool)
    r, c = grid.to_cell(x, y)
    hl, hw = int(half_length / grid.resolution), int(half_width / grid.resolution)
    mask[r - hw:r + hw, c - hl:c + hl] = True
    return replace(seg, mask=mask, area=int(mask.sum()), axes=(2 * half_length, 2 * half_width))


class LongToolBesideAGoal(StillImages):
    """A long target whose goal cannot be placed at the goal's yaw (the joint limits), and a
    second target whose goal spot lies beside the tool's goal, where the tool's far end swings
    when it is turned by +20 or +45 degrees. Sequencing prefers the tool throughout."""

    def __init__(self, grid):
        self.tool = _bar(grid, 0, 0.40, -0.15, (200.0, 40.0, 40.0))
        self.box = _segment(grid, 1, 0.62, -0.18, (40.0, 40.0, 200.0))
        self.tool_goal = _bar(grid, 0, 0.50, 0.0, (200.0, 40.0, 40.0))
        self.box_goal = _segment(grid, 1, 0.58, 0.05, (40.0, 40.0, 200.0))
        self.log, self.holding, self.home = [], None, set()

    @property
    def budget_left(self):
        return 60 - sum(1 for e in self.log if e[3])

    def execute(self, action, decision):
        executed = True
        near = lambda seg: np.hypot(action.x - seg.world_xy[0], action.y - seg.world_xy[1]) < 0.05  # noqa: E731
        if action.kind == "GRASP":
            self.holding = "tool" if near(self.tool) else "box" if near(self.box) else None
            what = self.holding
        elif action.kind == "PLACE":
            what = self.holding
            turn = np.degrees(np.arctan2(np.sin(action.theta), np.cos(action.theta)))
            at_goal = np.hypot(action.x - 0.5, action.y) < 0.06 if what == "tool" else near(self.box_goal)
            if what == "tool" and at_goal and round(turn) not in (20, 45):
                executed = False  # beyond the joint limits: only the turns toward +y reach it
            if executed:
                if at_goal:  # else it is set aside where it was
                    self.home.add(what)
                    setattr(self, what, self.tool_goal if what == "tool" else self.box_goal)
                self.holding = None
        else:
            what = None
        self.log.append((action.kind, what, decision.get("why"), executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)

    def next_object(self, *args, **kwargs):
        at_goal = {i for i, n in ((0, "tool"), (1, "box")) if n in self.home}
        left = [i for i in (0, 1) if i not in at_goal]
        return NextObject(chosen=left[0] if left else None, mask=self.tool.mask,
                          current_segments=[self.tool, self.box], goal_segments=[self.tool_goal, self.box_goal],
                          goal_of={0: 0, 1: 1}, at_goal=at_goal, scores={0: 0.9, 1: 0.5}, heightmap="heightmap")


def test_a_turned_placement_that_would_take_another_goal_objects_spot_waits_until_that_one_is_home(monkeypatch):
    # 16-20 selective episode 4 at d2bf89d: a banana that could not be placed at its goal's
    # yaw was placed turned by 45 degrees across the gelatin box's goal beside it; the box
    # then could not be placed at any yaw, and the episode was lost. Set aside instead, the
    # tool waits for the box, and takes that turn only once the box is home.
    agent, scene = agent_in(monkeypatch, LongToolBesideAGoal, GraspThenPush(), "PLACE", place_xy=(0.5, 0.0))
    goals = {0: scene.tool_goal, 1: scene.box_goal}
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "PLACE", *goals[seg.index].world_xy, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    done = [(kind, what, why) for kind, what, why, executed in scene.log if executed]
    assert done[:2] == [("GRASP", "tool", None), ("PLACE", "tool", "goal spot occupied (or placing failed): buffer it")], \
        scene.log
    refused = [e for e in scene.log[:scene.log.index(("PLACE", "tool", done[1][2], True))] if not e[3]]
    assert len(refused) == 1 + len(agent_module.PLACE_TURNS_DEG) - 2  # the goal's yaw and the turns that keep off the box's spot
    assert done[2:4] == [("GRASP", "box", None), ("PLACE", "box", "goal spot free: place it")]
    assert done[4][:2] == ("GRASP", "tool") and done[5][:2] == ("PLACE", "tool")
    assert scene.home == {"tool", "box"} and agent.stop_reason.startswith("done")


def test_turns_that_would_cover_another_goal_spot_come_after_setting_the_object_aside(monkeypatch):
    agent, scene = agent_in(monkeypatch, LongToolBesideAGoal, GraspThenPush(), "PLACE", place_xy=(0.5, 0.0))
    agent._goal_spots = {}
    nxt = scene.next_object()
    spots = agent._other_goal_spots(0, nxt)
    assert list(spots) == [1]
    grasp = Proposal("GRASP", 0.40, -0.15, 0.02, 0.0, "scripted")
    home = PlaceDecision("PLACE", 0.50, 0.0, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1))
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, **kw: (0.3, -0.25))
    plan = agent._held_plan(home, grasp, None, scene.tool, goal_spots=spots, may_intrude=False)
    kinds = [kind for kind, _ in plan]
    turns = [round(np.degrees(then[3])) for kind, then in plan if kind == "PLACE_TURNED"]
    # (The stand-in buffer spot is the same one every time: the other spots are last but one.)
    assert kinds == ["PLACE"] + ["PLACE_TURNED"] * 5 + ["BUFFER", "RETURN"] + ["PLACE_TURNED"] * 2 + \
        ["BUFFER"] * len(agent_module.OTHER_SPOT_TURNS) + ["PUT_BACK", "DISCARD"]
    # End for end (180), the bar covers its own goal spot and nothing else.
    assert turns == [-20, 180, -45, -90, 90, 20, 45] and plan.yields_to == {1}
    plan = agent._held_plan(home, grasp, None, scene.tool, goal_spots=spots, may_intrude=True)
    assert [round(np.degrees(then[3])) for kind, then in plan if kind == "PLACE_TURNED"] == [-20, 20, 180, -45, 45, -90, 90]
    assert not plan.yields_to
    assert agent._other_goal_spots(None, nxt) is None  # an object for the bin takes no spot


def test_the_spot_of_a_goal_object_already_home_is_left_to_the_planner(monkeypatch):
    agent, scene = agent_in(monkeypatch, LongToolBesideAGoal, GraspThenPush(), "PLACE", place_xy=(0.5, 0.0))
    agent._goal_spots = {}
    scene.home.add("box")
    scene.box = scene.box_goal
    assert agent._other_goal_spots(0, scene.next_object()) == {}


class BoxedInBesideAHomeBox(StillImages):
    """A non-target that no grasp can reach while a box stands at its goal beside it (by
    default a tall one 3.8 cm away: the hand's body would meet it); with the box elsewhere, it
    is grasped at once."""

    def __init__(self, grid, box_height=0.09, box_y=-0.23):
        self.peach = replace(_segment(grid, 0, 0.60, -0.16, (200.0, 120.0, 40.0)), max_height=0.05)
        self.box = replace(_segment(grid, 1, 0.60, box_y, (40.0, 40.0, 200.0)), max_height=box_height)
        self.box_height = box_height
        self.box_goal = replace(self.box, index=0)
        self.log, self.holding, self.gone, self.asides = [], None, False, []

    @property
    def budget_left(self):
        return 40 - sum(1 for e in self.log if e[3])

    def _box_home(self):
        return np.hypot(*np.subtract(self.box.world_xy, self.box_goal.world_xy)) < 0.01

    def execute(self, action, decision):
        near = lambda seg: np.hypot(action.x - seg.world_xy[0], action.y - seg.world_xy[1]) < 0.03  # noqa: E731
        executed, what = True, self.holding
        if action.kind == "GRASP":
            what = "peach" if not self.gone and near(self.peach) else "box" if near(self.box) else None
            executed = not (what == "peach" and self._box_home())
            self.holding = what if executed else None
        elif action.kind == "DISCARD":
            self.gone, self.holding = True, None
        elif action.kind == "PLACE" and self.holding == "box":
            grid = HeightmapGrid.for_world(scenario_from_dict({"name": "scripted"}).world)
            if not near(self.box_goal):
                self.asides.append((action.x, action.y))
            self.box = replace(self.box_goal, index=1) if near(self.box_goal) else replace(
                _segment(grid, 1, action.x, action.y, (40.0, 40.0, 200.0)), max_height=self.box_height)
            self.holding = None
        self.log.append((action.kind, what, decision.get("why"), executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)

    def next_object(self, *args, **kwargs):
        segments = ([] if self.gone else [self.peach]) + [self.box]
        at_goal = {1} if self._box_home() else set()
        scores = {i: 0.9 - 0.4 * i for i in (0, 1) if (i == 0 and not self.gone) or (i == 1 and not at_goal)}
        chosen = min(scores) if scores else None
        return NextObject(chosen=chosen, mask=None, current_segments=segments, goal_segments=[self.box_goal],
                          goal_of={0: None, 1: 0}, at_goal=at_goal, scores=scores, heightmap="heightmap")


@pytest.mark.parametrize("box_height, box_y", [(0.09, -0.23), (0.04, -0.20)], ids=["tall, 3.8 cm off", "low, 0.8 cm off"])
def test_a_neighbour_in_the_hands_way_is_moved_aside_and_comes_back_once_the_object_has_gone(
        monkeypatch, box_height, box_y):
    # 16-20 selective with swaps, episode 5 at d2bf89d: a peach beside a sugar box placed at its
    # goal could not be grasped at any jaw yaw, nor pushed, and was left on the table. 16-20
    # selective episode 0 at 7520f07: a lemon beside a sugar box placed at its goal, not counted
    # tall, likewise, and was left 11 cm off its own goal (the fingers need room on its sides).
    agent, scene = agent_in(monkeypatch, BoxedInBesideAHomeBox, GraspThenPush(), "PLACE", place_xy=(0.60, box_y),
                            box_height=box_height, box_y=box_y)
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index == 0 else "PLACE", 0.60, box_y, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    refused = [e for e in scene.log if not e[3]]
    assert len(refused) == 2 * agent_module.MAX_PLANS_PER_DECISION  # two decisions' worth, then room is made
    assert done == [("GRASP", "box"), ("PLACE", "box"), ("GRASP", "peach"), ("DISCARD", "peach"),
                    ("GRASP", "box"), ("PLACE", "box")], scene.log
    aside = next(e for e in scene.log if e[0] == "PLACE" and e[3])
    assert aside[2] == "goal spot occupied (or placing failed): buffer it"
    (x, y), = scene.asides  # out of the hand's way over the peach
    assert np.hypot(x - 0.60, y + 0.16) >= agent_module.MAKE_ROOM_CLEAR - 0.01
    assert scene.gone and scene._box_home() and agent.stop_reason.startswith("done")


class NamedFarInTheHandsWay(BoxedInBesideAHomeBox):
    """As BoxedInBesideAHomeBox, with the box 16 cm from the peach, beyond the reach at which a
    neighbour counts as in the way, but named by the refused grasps (their `in_the_way`: the
    hand's far end would meet it)."""

    def __init__(self, grid, **kw):
        super().__init__(grid, **kw)
        self.box_placed = []  # every placement of the box, at its goal or not

    def execute(self, action, decision):
        if action.kind == "PLACE" and self.holding == "box":
            self.box_placed.append((action.x, action.y))
        record = super().execute(action, decision)
        if action.kind == "GRASP" and not record.executed:
            record.decision = {**decision, "in_the_way": [tuple(self.box.world_xy)]}
        return record


def test_a_neighbour_named_in_the_hands_way_is_moved_away_from_where_it_stood(monkeypatch):
    # Table 3, 20 objects, unsequenced, episode 9 rebuilt at dda92ad: a goal object named by
    # another's refused grasps, already more than 15 cm from it, was asked to make room and set
    # down 0.3 cm from where it was picked up: no room was made. Moved aside for room, it goes
    # at least OTHER_SPOT_APART from where it stood too.
    agent, scene = agent_in(monkeypatch, NamedFarInTheHandsWay, GraspThenPush(), "PLACE", place_xy=(0.60, 0.0),
                            box_height=0.09, box_y=0.0)
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index == 0 else "PLACE", 0.60, 0.0, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    x, y = scene.box_placed[0]  # set aside for the peach
    assert np.hypot(x - 0.60, y - 0.0) >= agent_module.OTHER_SPOT_APART - 0.005, scene.box_placed
    assert np.hypot(x - 0.60, y + 0.16) >= agent_module.MAKE_ROOM_CLEAR - 0.01
    assert scene.gone and scene._box_home() and agent.stop_reason.startswith("done"), scene.log


class BoxedInAmongOthers(BoxedInBesideAHomeBox):
    """As BoxedInBesideAHomeBox, with three pears elsewhere on the table, each grasped at once
    and binned: there is always another object for the boxed-in one to give way to."""

    def __init__(self, grid, **kw):
        super().__init__(grid, **kw)
        self.pears = {2 + i: _segment(grid, 2 + i, 0.35, 0.05 + 0.1 * i, (40.0, 200.0, 40.0)) for i in range(3)}
        self.binned = []

    def execute(self, action, decision):
        if action.kind == "GRASP":
            pear = next((i for i, p in self.pears.items() if np.hypot(action.x - p.world_xy[0],
                                                                       action.y - p.world_xy[1]) < 0.03), None)
            if pear is not None:
                self.holding = pear
                self.log.append((action.kind, "pear", decision.get("why"), True))
                return SimpleNamespace(executed=True, success=True, decision=decision)
        if action.kind == "DISCARD" and self.holding in self.pears:
            self.binned.append(self.pears.pop(self.holding))
            self.holding = None
            self.log.append((action.kind, "pear", decision.get("why"), True))
            return SimpleNamespace(executed=True, success=True, decision=decision)
        return super().execute(action, decision)

    def next_object(self, *args, **kwargs):
        nxt = super().next_object()
        if nxt.chosen is None and not self.pears:
            return nxt
        scores = {**nxt.scores, **{i: 0.3 - 0.05 * i for i in self.pears}}
        return replace(nxt, chosen=min(nxt.scores) if nxt.scores else min(self.pears),
                       current_segments=nxt.current_segments + list(self.pears.values()), scores=scores,
                       goal_of={**nxt.goal_of, **{i: None for i in self.pears}})


def test_an_object_that_keeps_giving_way_gets_room_asked_for_it(monkeypatch):
    # Table 3, 20 objects, position graph, episode 7 at 1baf4ae: a plum whose grasps all met a
    # foam brick and a pudding box gave way to the next object in each of six decisions, some
    # other object moving in between, and room was never asked for it.
    # (The selector's proposals run out within a decision, as the heuristic's eight did.)
    agent, scene = agent_in(monkeypatch, BoxedInAmongOthers, GraspsThenNothing(), "PLACE", place_xy=(0.60, -0.23))
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "PLACE" if seg.index == 1 else "BIN", 0.60, -0.23, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    # Given way once (a pear goes), then, boxed in as before, room is asked: the box is set
    # aside, the peach goes to the bin, the box goes home; then the other pears.
    assert done[:8] == [("GRASP", "pear"), ("DISCARD", "pear"), ("GRASP", "box"), ("PLACE", "box"),
                        ("GRASP", "peach"), ("DISCARD", "peach"), ("GRASP", "box"), ("PLACE", "box")], scene.log
    assert scene.gone and scene._box_home() and not scene.pears, scene.log


def test_objects_not_in_the_goal_keep_their_keys_across_looks_and_alike_ones_get_their_own(monkeypatch):
    # Table 3, 20 objects at 1baf4ae: by look alone, a plum's key changed when its mean colour
    # crossed a step of the coarse code (what had been tried on it was forgotten), and a lemon
    # and a banana shared a key (each had the other's attempts).
    from tamp_rearr.policy.agent_memory import AgentMemory

    agent, _ = scripted_agent(monkeypatch, "BIN")
    grid = HeightmapGrid.for_world(agent.scenario.world)
    lemon = _segment(grid, 0, 0.40, 0.10, (170.0, 160.0, 60.0))
    banana = _segment(grid, 1, 0.55, -0.10, (165.0, 165.0, 65.0))  # the same coarse look
    plum = _segment(grid, 2, 0.60, 0.20, (100.0, 59.0, 60.0))

    def look(*segs):
        return NextObject(chosen=0, mask=None, current_segments=list(segs), goal_segments=[], goal_of={},
                          scores={s.index: 0.5 for s in segs}, heightmap="heightmap")

    memory = AgentMemory()
    _, first = agent._keyed_segments(look(lemon, banana, plum), memory)
    assert agent._key(lemon, None) == agent._key(banana, None) and first[0] != first[1]
    assert len(set(first.values())) == 3
    # Next look: the banana was pushed 8 cm, the plum is seen a little redder (across a step),
    # and the segments come in another order.
    pushed = replace(banana, index=0, world_xy=(0.55, -0.02))
    redder = replace(plum, index=1, mean_color=(101.0, 61.0, 60.0))
    _, second = agent._keyed_segments(look(pushed, redder, replace(lemon, index=2)), memory)
    assert agent._key(redder, None) != agent._key(plum, None)
    assert (second[0], second[1], second[2]) == (first[1], first[2], first[0])


class BoxedInAndUnpushable(BoxedInBesideAHomeBox):
    """As BoxedInBesideAHomeBox, and no push of the object can be planned while the box is home
    (every push would start on top of a neighbour)."""

    def execute(self, action, decision):
        if action.kind == "PUSH" and self._box_home():
            self.log.append((action.kind, "peach", decision.get("why"), False))
            return SimpleNamespace(executed=False, success=False, decision=decision)
        return super().execute(action, decision)


class GraspsThenNothing:
    """Like the heuristic among goal objects: three grasp proposals, then nothing at all (every
    push would shove the object into an object at its goal or a tall neighbour)."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        if history.plan_failures + history.grasp_failures >= 3 and force != "GRASP":
            return None, {"proposal": "nothing to push"}
        return Proposal("GRASP", seg.world_xy[0], seg.world_xy[1], 0.03, 0.3 * history.plan_failures,
                        "scripted"), {"proposal": "GRASP"}


class PushesUntilItMoves:
    """Like the heuristic on an object too wide for the jaw as it lies: no grasp, a push; once
    that push is refused, nothing (every push left starts on a neighbour); once it has been
    pushed, a grasp (it lies clear of what kept the jaw off it)."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        if history.pushes == 0 and force != "GRASP":
            if history.failed_pushes:
                return None, {"proposal": "nothing to push"}
            return Proposal("PUSH", seg.world_xy[0], seg.world_xy[1], 0.0, 0.0, "scripted"), {"proposal": "PUSH"}
        return Proposal("GRASP", seg.world_xy[0], seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": "GRASP"}


class NothingWhileBoxedIn:
    """Like the heuristic on a large marker lying against a bowl at its goal: for the object
    (segment 0), nothing at all while the box stands at its goal (every grasp would close on the
    box too, no push is offered), so nothing is ever tried; a grasp once the box has moved."""

    name = "scripted"
    scene = None  # the scripted scene, set by the test

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        if seg.index == 0 and self.scene._box_home():
            return None, {"proposal": "nothing to push"}
        return Proposal("GRASP", seg.world_xy[0], seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": "GRASP"}


@pytest.mark.parametrize("scene_class, selector", [
    # 16-20 selective episode 13 at db84833: a Rubik's cube among goal objects at their goals.
    # The selector offered a few grasps, all refused, then pushes, all refused; room was only
    # asked after eight refused grasps in one decision, so none was, and the cube stayed.
    (BoxedInAndUnpushable, GraspsThenPushes()),
    # Table 3, 20 objects, accessibility graph, episode 0 (replayed at ef4aa37): a flat
    # screwdriver beside a standing mustard bottle, its grasps all refused (the hand met the
    # bottle), no push offered. Once its proposals were used up, each later decision ended at
    # "nothing to push" before room could be asked, and spent one of its attempts, until none
    # was left and the agent gave up on it.
    (BoxedInBesideAHomeBox, GraspsThenNothing()),
    # Table 3, 20 objects, graph none, episode 1 at 1baf4ae: a pudding box at the near edge had
    # no grasp proposed, and its one push would have started on a neighbour. Each later
    # decision found nothing to push and spent an attempt, five in all without a step logged,
    # and it was left on the table: room is asked for once a push of it was refused, too.
    (BoxedInAndUnpushable, PushesUntilItMoves()),
    # Table 3, 20 objects, graph none and accessibility, episode 5 at 1baf4ae: a large marker
    # against a bowl at its goal was offered nothing from the first look on, spent its attempts
    # in decisions that logged no step, and was given up.
    (BoxedInBesideAHomeBox, NothingWhileBoxedIn()),
], ids=["pushes refused", "nothing to push", "no grasp, its push refused", "nothing offered at all"])
def test_an_object_the_selector_runs_out_of_grasps_for_and_cannot_push_gets_room(monkeypatch, scene_class, selector):
    agent, scene = agent_in(monkeypatch, scene_class, selector, "PLACE", place_xy=(0.60, -0.23))
    selector.scene = scene
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index == 0 else "PLACE", 0.60, -0.23, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed and kind != "PUSH"]
    assert done == [("GRASP", "box"), ("PLACE", "box"), ("GRASP", "peach"), ("DISCARD", "peach"),
                    ("GRASP", "box"), ("PLACE", "box")], scene.log
    assert scene.gone and scene._box_home() and agent.stop_reason.startswith("done")


def test_a_neighbour_that_cannot_make_room_is_not_asked_again_until_the_scene_changes(monkeypatch):
    # Replayed from Table 3, 20 objects, graph none, episode 5 at 1baf4ae: a large marker offered
    # nothing asked a sugar box with nowhere to go to make room, and, the request not counting
    # as made, asked it again every other decision, an attempt spent each round, the scene
    # unchanged, until the marker was out of attempts.
    selector = NothingWhileBoxedIn()
    agent, scene = agent_in(monkeypatch, BoxedInBesideAHomeBox, selector, "PLACE", place_xy=(0.60, -0.23))
    selector.scene = scene
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index == 0 else "PLACE", 0.60, -0.23, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    monkeypatch.setattr(agent, "_buffer_spot", lambda *args, **kwargs: None)  # nowhere for the box
    decide, box_decisions = selector.decide, []

    def counting(hm, net_hm, seg, history, force=None, protected=None):
        box_decisions.append(seg.index == 1)
        return decide(hm, net_hm, seg, history, force, protected)

    selector.decide = counting
    agent.run(scene)
    assert sum(box_decisions) == 1, box_decisions  # asked once: nothing has changed since
    assert not scene.log and not scene.gone  # nothing could be done
    assert agent.stop_reason.startswith("gave up: every object left"), agent.stop_reason


class BlockedByATallNeighbourBeyondALowOne(StillImages):
    """A non-target (a pudding box) between two goal objects at their goals: a low marker 3 mm
    from it and a tall mustard bottle 1.8 cm from it. No grasp of it can be planned while the
    bottle stands there, and the refusals name the bottle (the motion layer's `in_the_way`)."""

    def __init__(self, grid):
        self.grid = grid
        self.box = replace(_segment(grid, 0, 0.60, -0.16, (200.0, 120.0, 40.0)), max_height=0.05)
        self.spots = {"marker": (0.60, -0.125), "bottle": (0.60, -0.21)}
        self.heights = {"marker": 0.02, "bottle": 0.18}
        self.where = dict(self.spots)
        self.log, self.holding, self.gone, self.asides = [], None, False, []

    @property
    def budget_left(self):
        return 40 - sum(1 for e in self.log if e[3])

    def _seg(self, name, index, xy):
        return replace(_segment(self.grid, index, *xy, (40.0, 40.0, 200.0)), max_height=self.heights[name])

    def _home(self, name):
        return np.hypot(*np.subtract(self.where[name], self.spots[name])) < 0.01

    def execute(self, action, decision):
        near = lambda xy: np.hypot(action.x - xy[0], action.y - xy[1]) < 0.015  # noqa: E731
        executed, what = True, self.holding
        if action.kind == "GRASP":
            what = "box" if not self.gone and near(self.box.world_xy) else next(
                (n for n, xy in self.where.items() if near(xy)), None)
            if what == "box" and self._home("bottle"):
                executed, decision = False, {**decision, "in_the_way": [list(self.spots["bottle"])]}
            self.holding = what if executed else None
        elif action.kind == "DISCARD":
            self.gone, self.holding = True, None
        elif action.kind == "PLACE" and self.holding in self.where:
            if not near(self.spots[self.holding]):
                self.asides.append(self.holding)
            self.where[self.holding], self.holding = (action.x, action.y), None
        self.log.append((action.kind, what, decision.get("why"), executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)

    def next_object(self, *args, **kwargs):
        segments = ([] if self.gone else [self.box]) + [self._seg("marker", 1, self.where["marker"]),
                                                        self._seg("bottle", 2, self.where["bottle"])]
        at_goal = {i for i, n in ((1, "marker"), (2, "bottle")) if self._home(n)}
        scores = {s.index: 0.9 - 0.3 * s.index for s in segments if s.index not in at_goal}
        goals = [self._seg("marker", 0, self.spots["marker"]), self._seg("bottle", 1, self.spots["bottle"])]
        return NextObject(chosen=min(scores) if scores else None, mask=None, current_segments=segments,
                          goal_segments=goals, goal_of={0: None, 1: 0, 2: 1}, at_goal=at_goal, scores=scores,
                          heightmap="heightmap")


def test_room_is_asked_of_the_neighbour_the_refused_grasps_would_meet_not_of_the_nearest(monkeypatch):
    # Table 3, 10 objects, accessibility graph, episode 13 at e5dee1f: a pudding box's
    # pre-grasps met a standing mustard bottle 6 cm away; room was asked of a low marker
    # nearer to it, which did not help, until the step budget was spent.
    agent, scene = agent_in(monkeypatch, BlockedByATallNeighbourBeyondALowOne, GraspThenPush(), "PLACE",
                            place_xy=(0.60, -0.21))
    goals = {1: scene.spots["marker"], 2: scene.spots["bottle"]}
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index == 0 else "PLACE", *goals.get(seg.index, (0.6, -0.16)), 0.0, 0.9, 0.0, np.zeros(1),
        np.zeros(1)))
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done == [("GRASP", "bottle"), ("PLACE", "bottle"), ("GRASP", "box"), ("DISCARD", "box"),
                    ("GRASP", "bottle"), ("PLACE", "bottle")], scene.log
    assert scene.asides == ["bottle"] and scene.gone and scene._home("bottle") and scene._home("marker")
    assert agent.stop_reason.startswith("done")


class BlockedBoxAndALemon(BlockedByATallNeighbourBeyondALowOne):
    """The same, with a lemon to clear away that the camera sees once the tall bottle has been
    moved aside (the bottle hid it), and that the sequencer then puts first."""

    def __init__(self, grid):
        super().__init__(grid)
        self.lemon = replace(_segment(grid, 3, 0.45, 0.12, (200.0, 200.0, 40.0)), max_height=0.05)
        self.lemon_gone = False

    def execute(self, action, decision):
        if action.kind == "GRASP" and np.hypot(action.x - 0.45, action.y - 0.12) < 0.015:
            self.holding = "lemon"
            self.log.append(("GRASP", "lemon", decision.get("why"), True))
            return SimpleNamespace(executed=True, success=True, decision=decision)
        if action.kind == "DISCARD" and self.holding == "lemon":
            self.lemon_gone, self.holding = True, None
            self.log.append(("DISCARD", "lemon", decision.get("why"), True))
            return SimpleNamespace(executed=True, success=True, decision=decision)
        return super().execute(action, decision)

    def next_object(self, *args, **kwargs):
        nxt = super().next_object(*args, **kwargs)
        if self.lemon_gone or not self.asides:
            return nxt
        scores = {**nxt.scores, 3: 0.95}
        return replace(nxt, chosen=max(scores, key=scores.get), current_segments=nxt.current_segments + [self.lemon],
                       goal_of={**nxt.goal_of, 3: None}, scores=scores)


def test_the_object_a_neighbour_was_moved_aside_for_goes_next(monkeypatch):
    # Table 3, 20 objects, no graph, episode 1 at 534ed6c: a sugar box standing at its goal was
    # moved aside for a boxed-in Rubik's cube; the sequencer's next object was taken instead,
    # then the box was put back before the cube's turn, and the cube was never grasped. The room
    # made is used at once.
    agent, scene = agent_in(monkeypatch, BlockedBoxAndALemon, GraspThenPush(), "PLACE", place_xy=(0.60, -0.21))
    goals = {1: scene.spots["marker"], 2: scene.spots["bottle"]}
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index in (0, 3) else "PLACE", *goals.get(seg.index, (0.6, -0.16)), 0.0, 0.9, 0.0,
        np.zeros(1), np.zeros(1)))
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done[:4] == [("GRASP", "bottle"), ("PLACE", "bottle"), ("GRASP", "box"), ("DISCARD", "box")], scene.log
    assert scene.gone and scene.lemon_gone and scene._home("bottle") and agent.stop_reason.startswith("done")


class LandsOffItsGoal(StillImages):
    """A target that lands `off` (3 cm) off its goal's centre however it is placed (a mug set
    down by its rim, its handle turned): more than the sequencing's at-goal tolerance, within
    the paper's completion tolerance."""

    off = 0.03

    def __init__(self, grid):
        self.grid = grid
        self.mug = _segment(grid, 0, 0.40, -0.15, (200.0, 200.0, 200.0))
        self.goal = _segment(grid, 0, 0.55, 0.10, (200.0, 200.0, 200.0))
        self.log, self.holding = [], False

    @property
    def budget_left(self):
        return 40 - sum(1 for e in self.log if e[1])

    def execute(self, action, decision):
        if action.kind == "GRASP":
            self.holding = True
        elif action.kind == "PLACE":
            self.holding = False
            self.mug = _segment(self.grid, 0, action.x - self.off, action.y, (200.0, 200.0, 200.0))
        self.log.append((action.kind, True))
        return SimpleNamespace(executed=True, success=True, decision=decision)

    def next_object(self, *args, **kwargs):
        return NextObject(chosen=0, mask=self.mug.mask, current_segments=[self.mug], goal_segments=[self.goal],
                          goal_of={0: 0}, scores={0: 0.9}, heightmap="heightmap")


def test_a_goal_object_placed_twice_near_its_goal_is_left_there(monkeypatch):
    # 16-20 selective episode 3 at 6ddbc8b: a mug placed by its rim was seen 2-3 cm off its
    # goal's centre after every placement, and was picked up and put back six times.
    agent, scene = agent_in(monkeypatch, LandsOffItsGoal, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    agent.run(scene)
    assert [kind for kind, _ in scene.log] == ["GRASP", "PLACE"] * agent_module.MAX_GOAL_PLACEMENTS
    assert agent.stop_reason.startswith("done")


class LandsFartherOffItsGoal(LandsOffItsGoal):
    off = 0.045  # within the 5 cm that counts as seen, but with no margin for what seeing gets wrong


class LandsHalfSeen(LandsOffItsGoal):
    """Lands 3 cm off its goal with only half of it seen (cut off by the edge of view)."""

    def execute(self, action, decision):
        record = super().execute(action, decision)
        if action.kind == "PLACE":
            mask = self.mug.mask.copy()
            rows = np.nonzero(mask.any(axis=1))[0]
            mask[rows[: len(rows) // 2]] = False
            self.mug = replace(self.mug, mask=mask, area=int(mask.sum()))
        return record


def test_a_goal_object_only_half_seen_near_its_goal_is_not_left_there(monkeypatch):
    # Table 2, 3-7 objects, episode 14 at 4e023be: a flat screwdriver tipped onto its side at the
    # near edge, half of it seen, was taken for 3.3 cm off its goal and left there 7.6 cm off.
    agent, scene = agent_in(monkeypatch, LandsHalfSeen, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    agent.run(scene)
    assert sum(kind == "PLACE" for kind, _ in scene.log) > agent_module.MAX_GOAL_PLACEMENTS
    assert not agent.stop_reason.startswith("done")


def test_a_goal_object_seen_just_within_the_completion_tolerance_is_not_left_there(monkeypatch):
    # Left there when seen within 5 cm after two placements, a banana ended 6.1 cm off its goal
    # (Table 3, 10 objects, position graph, episode 1 at 35b8c58) and the episode was lost.
    agent, scene = agent_in(monkeypatch, LandsFartherOffItsGoal, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    agent.run(scene)
    placements = sum(kind == "PLACE" for kind, _ in scene.log)
    assert placements > agent_module.MAX_GOAL_PLACEMENTS
    assert not agent.stop_reason.startswith("done")



class GraspsOffCentre:
    """Grasps `off` (m) along x from the segment's centre once the object has been placed."""

    name = "scripted"

    def __init__(self, off):
        self.off, self.calls = off, 0

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        self.calls += 1
        off = self.off if self.calls > 1 else 0.0
        return Proposal("GRASP", seg.world_xy[0] + off, seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": "GRASP"}


@pytest.mark.parametrize("off, again", [(0.01, True), (0.057, False)], ids=["near its middle", "by its end"])
def test_a_goal_object_just_off_its_goal_is_taken_again_only_near_its_middle(monkeypatch, off, again):
    # Table 3, 10 objects, position graph, episode 0 at e30363a: a banana 2.06 cm off its goal
    # after its placement was taken again 5.7 cm from its middle, hung 42 degrees in the jaw,
    # toppled as it was set down, and ended 8.4 cm off.
    agent, scene = agent_in(monkeypatch, LandsOffItsGoal, GraspsOffCentre(off), "PLACE", place_xy=(0.55, 0.10))
    agent.run(scene)
    kinds = [kind for kind, _ in scene.log]
    assert kinds == (["GRASP", "PLACE"] * agent_module.MAX_GOAL_PLACEMENTS if again else ["GRASP", "PLACE"])
    assert agent.stop_reason.startswith("done")

class OffItsGoalAndBoxedIn(StillImages):
    """A target seen `offset` from its goal whose grasps the arm cannot plan; a push of it would
    execute (and carry it off in whatever direction had free space)."""

    def __init__(self, grid, offset):
        self.target = _segment(grid, 0, 0.55 + offset, 0.10, (200.0, 40.0, 40.0))
        self.goal = _segment(grid, 0, 0.55, 0.10, (200.0, 40.0, 40.0))
        self.log, self.holding = [], False

    @property
    def budget_left(self):
        return 20 - sum(1 for e in self.log if e[1])

    def execute(self, action, decision):
        executed = action.kind != "GRASP"
        self.log.append((action.kind, executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)

    def next_object(self, *args, **kwargs):
        return NextObject(chosen=0, mask=self.target.mask, current_segments=[self.target], goal_segments=[self.goal],
                          goal_of={0: 0}, scores={0: 0.9}, heightmap="heightmap")


class GraspsThenPushesUnlessGraspOnly(GraspsThenPushes):
    """GraspsThenPushes that keeps to grasps when told to (force="GRASP"), as both selectors do."""

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        if force == "GRASP":
            return Proposal("GRASP", seg.world_xy[0], seg.world_xy[1], 0.03, 0.3 * history.plan_failures,
                            "scripted"), {"proposal": "GRASP"}
        return super().decide(hm, net_hm, seg, history, force, protected)


@pytest.mark.parametrize("offset, pushed", [(0.03, False), (0.08, True)])
def test_a_goal_object_near_its_goal_is_grasped_never_pushed(monkeypatch, offset, pushed):
    # 16-20 swaps episode 3 at 6ddbc8b: a flat screwdriver nudged a few cm off its goal had a
    # push chosen for it, which carried it 7.7 cm from its goal; the episode was lost. Within
    # the completion tolerance it is only grasped; farther off, a push may free it as before.
    agent, scene = agent_in(monkeypatch, OffItsGoalAndBoxedIn, GraspsThenPushesUnlessGraspOnly(), "PLACE",
                            place_xy=(0.55, 0.10), offset=offset)
    agent.run(scene)
    assert any(kind == "PUSH" for kind, _ in scene.log) == pushed, scene.log
    assert any(kind == "GRASP" for kind, _ in scene.log)


def test_pushes_keep_out_of_goal_objects_near_their_goal_as_out_of_those_at_it(monkeypatch):
    selector = RecordingPushes()
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    agent.actions = selector
    grid = HeightmapGrid.for_world(agent.scenario.world)
    near = _segment(grid, 2, 0.43, 0.15, (40.0, 200.0, 40.0))  # 3 cm off its goal
    far = _segment(grid, 3, 0.30, -0.20, (200.0, 200.0, 40.0))  # 12 cm off its goal
    goals = [scene.goal, _segment(grid, 1, 0.40, 0.15, (40.0, 200.0, 40.0)),
             _segment(grid, 2, 0.30, -0.08, (200.0, 200.0, 40.0))]
    nxt = NextObject(chosen=0, mask=scene.target.mask, current_segments=[scene.target, scene.occupant, near, far],
                     goal_segments=goals, goal_of={0: 0, 1: None, 2: 1, 3: 2}, scores={0: 0.9, 1: 0.5},
                     heightmap="heightmap")
    agent.trace, agent._moved, agent._sites, agent._site_keys, agent._scene_changes = [], {}, [], [], 0
    from tamp_rearr.policy.agent import AgentMemory

    agent._act(scene, "current image", nxt, AgentMemory())
    assert selector.protected and all(np.array_equal(p, near.mask) for p in selector.protected)


class CrowdedGoalSpot(StillImages):
    """A target whose goal spot lies 3.8 cm from a tall box standing at its own goal: no
    placement at the target's goal can be planned while the box is there (the hand meets it),
    anywhere else can."""

    def __init__(self, grid):
        self.grid = grid
        self.target_goal = _segment(grid, 0, 0.55, 0.10, (200.0, 40.0, 40.0))
        self.box_goal = replace(_segment(grid, 1, 0.55, 0.17, (40.0, 40.0, 200.0)), max_height=0.09)
        self.where = {"target": (0.40, -0.15), "box": self.box_goal.world_xy}
        self.log, self.holding, self.asides = [], None, []

    @property
    def budget_left(self):
        return 40 - sum(1 for e in self.log if e[3])

    def _at(self, what, goal):
        return np.hypot(*np.subtract(self.where[what], goal.world_xy)) < 0.01

    def _box_in_the_way(self):
        return self._at("box", self.box_goal)

    def execute(self, action, decision):
        near = lambda xy: np.hypot(action.x - xy[0], action.y - xy[1]) < 0.03  # noqa: E731
        executed, what = True, self.holding
        if action.kind == "GRASP":
            what = next((w for w, xy in self.where.items() if near(xy)), None)
            self.holding = what
        elif action.kind == "PLACE":
            executed = not (what == "target" and near(self.target_goal.world_xy) and self._box_in_the_way())
            if executed:
                self.where[what], self.holding = (action.x, action.y), None
                if what == "box" and not self._at("box", self.box_goal):
                    self.asides.append((action.x, action.y))
        reason = "placed" if executed else "a neighbour is in the way of the place (the hand or the held object would hit it)"
        self.log.append((action.kind, what, decision.get("why"), executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision, reason=reason)

    def next_object(self, *args, **kwargs):
        target = _segment(self.grid, 0, *self.where["target"], (200.0, 40.0, 40.0))
        box = replace(_segment(self.grid, 1, *self.where["box"], (40.0, 40.0, 200.0)), max_height=self.box_goal.max_height)
        at_goal = {i for i, (w, g) in enumerate((("target", self.target_goal), ("box", self.box_goal))) if self._at(w, g)}
        left = [i for i in (0, 1) if i not in at_goal]
        return NextObject(chosen=left[0] if left else None, mask=target.mask, current_segments=[target, box],
                          goal_segments=[self.target_goal, self.box_goal], goal_of={0: 0, 1: 1}, at_goal=at_goal,
                          scores={i: 0.9 - 0.4 * i for i in left}, heightmap="heightmap")


def test_a_neighbour_in_the_way_of_a_goal_placement_is_moved_aside_and_comes_back(monkeypatch):
    # 16-20 selective episode 4 at 6ddbc8b: a banana was refused at its goal's yaw and all six
    # turns between neighbours placed before it, and set aside three times.
    agent, scene = agent_in(monkeypatch, CrowdedGoalSpot, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    _placed_at_their_goals(monkeypatch, agent, scene)
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    refused = [e for e in scene.log if not e[3]]
    assert len(refused) == 1 + len(agent_module.PLACE_TURNS_DEG)  # the goal's yaw and every turn, once
    assert done == [("GRASP", "target"), ("PLACE", "target"),  # set aside
                    ("GRASP", "box"), ("PLACE", "box"),  # out of the way
                    ("GRASP", "target"), ("PLACE", "target"),  # home
                    ("GRASP", "box"), ("PLACE", "box")], scene.log  # home again
    (x, y), = scene.asides
    assert np.hypot(x - 0.55, y - 0.10) >= agent_module.MAKE_ROOM_CLEAR - 0.01
    assert scene._at("target", scene.target_goal) and scene._at("box", scene.box_goal)
    assert agent.stop_reason.startswith("done")


class BoxOverTheGoalSpot(CrowdedGoalSpot):
    """As CrowdedGoalSpot, but the tall box stands beside the target's goal only at the start:
    its own goal is 23 cm away, and nowhere else on the table is free for setting it down."""

    start, height = (0.55, 0.17), 0.09  # where the box stands at first; how tall it is

    def __init__(self, grid):
        super().__init__(grid)
        self.box_goal = replace(_segment(grid, 1, 0.35, 0.22, (40.0, 40.0, 200.0)), max_height=self.height)
        self.where["box"] = self.start

    def _box_in_the_way(self):
        return np.hypot(*np.subtract(self.where["box"], self.start)) < 0.01


def _placed_at_their_goals(monkeypatch, agent, scene):
    """The placer stood in for: each object of a CrowdedGoalSpot goes to its own goal."""
    goals = {0: scene.target_goal.world_xy, 1: scene.box_goal.world_xy}
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "PLACE", *goals[seg.index], 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))


def test_a_neighbour_asked_to_make_room_with_no_buffer_spot_free_goes_to_its_own_goal(monkeypatch):
    # Table 3, 20 objects, accessibility graph, episode 5 at 1baf4ae: a mug's handle lay over a
    # plum's goal spot, and the plum was refused there 32 times. Room was asked of the mug, but
    # no buffer spot was free for it, so it was left where it stood (the request lapsed with no
    # step taken) until the agent gave the plum up. Its own goal was free, 40 cm away.
    agent, scene = agent_in(monkeypatch, BoxOverTheGoalSpot, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    _placed_at_their_goals(monkeypatch, agent, scene)
    monkeypatch.setattr(agent, "_buffer_spot", lambda *args, **kwargs: None)  # nowhere free
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done == [("GRASP", "target"), ("PLACE", "target"),  # put back where it was
                    ("GRASP", "box"), ("PLACE", "box"),  # home: out of the way
                    ("GRASP", "target"), ("PLACE", "target")], scene.log  # home
    assert scene._at("target", scene.target_goal) and scene._at("box", scene.box_goal)
    assert agent.stop_reason.startswith("done")


class LowNeighbourBesideTheGoal(BoxOverTheGoalSpot):
    """As BoxOverTheGoalSpot, but what keeps the target from its goal is a low box 2.8 cm off
    the goal's outline (too far and too low to be asked to make room), and room is left for
    setting objects down."""

    start, height = (0.55, 0.16), 0.02


def test_attempts_spent_set_aside_from_a_crowded_goal_come_back_once_a_neighbour_there_has_moved(monkeypatch):
    # Table 3, 20 objects, accessibility graph, episode 11 at 1baf4ae: an apple was taken up six
    # times and set aside each time, every placement at its goal meeting a banana or a
    # screwdriver beside it; both went to their own goals later, but the apple's attempts were
    # spent and the agent gave it up.
    monkeypatch.setattr(agent_module, "MAX_ATTEMPTS_PER_OBJECT", 2)
    agent, scene = agent_in(monkeypatch, LowNeighbourBesideTheGoal, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    _placed_at_their_goals(monkeypatch, agent, scene)
    # As when nothing else could be taken meanwhile: the target is taken up again at once.
    monkeypatch.setattr(agent, "_crowded_waits", lambda key, memory: False)
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done == [("GRASP", "target"), ("PLACE", "target"),  # set aside
                    ("GRASP", "target"), ("PLACE", "target"),  # set aside again: its attempts are spent
                    ("GRASP", "box"), ("PLACE", "box"),  # home, away from the target's goal
                    ("GRASP", "target"), ("PLACE", "target")], scene.log  # home: its attempts came back
    assert scene._at("target", scene.target_goal) and scene._at("box", scene.box_goal)
    assert agent.stop_reason.startswith("done"), agent.stop_reason


def test_an_object_set_aside_from_a_crowded_goal_waits_while_the_others_go_first(monkeypatch):
    # Table 3, 20 objects, graph none, episode 14 at 1baf4ae, rebuilt at bff7d92 from step 90:
    # a large marker was taken up, refused at its goal (a sugar box set aside beside it in the
    # way) and set aside four times over, 40 steps, before the box, after it in the sequencer's
    # order, had its turn; the box went home, and the marker after it.
    agent, scene = agent_in(monkeypatch, LowNeighbourBesideTheGoal, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    _placed_at_their_goals(monkeypatch, agent, scene)
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done == [("GRASP", "target"), ("PLACE", "target"),  # set aside
                    ("GRASP", "box"), ("PLACE", "box"),  # the box next, though ordered after the target
                    ("GRASP", "target"), ("PLACE", "target")], scene.log  # home
    refused = [e for e in scene.log if not e[3]]
    assert len(refused) == 1 + len(agent_module.PLACE_TURNS_DEG)  # refused at its goal in one round only
    assert scene._at("target", scene.target_goal) and scene._at("box", scene.box_goal)
    assert agent.stop_reason.startswith("done"), agent.stop_reason


class OccupantWithACrowdedGoal(StillImages):
    """A cube whose goal spot a bowl covers; the bowl's own goal is crowded by a box that is not
    in the goal (every placement of the bowl there is refused while it stands there), low and
    3 cm off the goal's outline (too far and too low to be asked to make room), and nowhere else
    on the table is free for setting anything down."""

    def __init__(self, grid):
        self.grid = grid
        self.goals = {"cube": (0.40, -0.10), "bowl": (0.55, 0.10)}
        self.where = {"cube": (0.35, 0.20), "bowl": self.goals["cube"], "box": (0.55, 0.165)}
        self.log, self.holding = [], None

    @property
    def budget_left(self):
        return 60 - sum(1 for e in self.log if e[3])

    def _at(self, what, xy):
        return what in self.where and np.hypot(*np.subtract(self.where[what], xy)) < 0.01

    def execute(self, action, decision):
        near = lambda xy: np.hypot(action.x - xy[0], action.y - xy[1]) < 0.03  # noqa: E731
        executed, what = True, self.holding
        if action.kind == "GRASP":
            what = next((w for w, xy in self.where.items() if near(xy)), None)
            self.holding = what
        elif action.kind == "PLACE":
            executed = not (what == "bowl" and near(self.goals["bowl"]) and "box" in self.where)
            if executed:
                self.where[what], self.holding = (action.x, action.y), None
        elif action.kind == "DISCARD":
            del self.where[what]
            self.holding = None
        reason = "placed" if executed else "a neighbour is in the way of the place (the hand or the held object would hit it)"
        self.log.append((action.kind, what, decision.get("why"), executed))
        return SimpleNamespace(executed=executed, success=executed, decision=decision, reason=reason)

    def next_object(self, *args, **kwargs):
        names = [n for n in ("cube", "bowl", "box") if n in self.where]
        colours = {"cube": (200.0, 40.0, 40.0), "bowl": (40.0, 40.0, 200.0), "box": (40.0, 200.0, 40.0)}
        index = {"cube": 0, "bowl": 1, "box": 2}
        segments = [_segment(self.grid, index[n], *self.where[n], colours[n]) for n in names]
        goal_segments = [_segment(self.grid, i, *self.goals[n], colours[n]) for i, n in enumerate(("cube", "bowl"))]
        at_goal = {index[n] for n in ("cube", "bowl") if self._at(n, self.goals[n])}
        scores = {index[n]: 0.9 - 0.3 * index[n] for n in names if index[n] not in at_goal}
        return NextObject(chosen=min(scores) if scores else None, mask=segments[0].mask, current_segments=segments,
                          goal_segments=goal_segments, goal_of={0: 0, 1: 1, 2: None}, at_goal=at_goal, scores=scores,
                          heightmap="heightmap")


def test_an_occupant_just_put_back_from_its_crowded_goal_is_not_cleared_again_until_that_changes(monkeypatch):
    # Table 3, 20 objects, position graph, episode 15 at 1baf4ae, rebuilt at 6c77e6f: a bowl
    # on another object's goal spot was taken up to clear it, refused at its own goal eight
    # times and put back, and at once taken up again, refused and put back the same way.
    agent, scene = agent_in(monkeypatch, OccupantWithACrowdedGoal, GraspThenPush(), "PLACE", place_xy=(0.40, -0.10))
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        *{0: ("BUFFER" if scene._at("bowl", scene.goals["cube"]) else "PLACE", *scene.goals["cube"]),
          1: ("PLACE", *scene.goals["bowl"]), 2: ("BIN", 0.0, 0.0)}[seg.index],
        0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    monkeypatch.setattr(agent, "_buffer_spot", lambda *args, **kwargs: None)  # nowhere free
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done == [("GRASP", "bowl"), ("PLACE", "bowl"),  # put back: its goal is crowded
                    ("GRASP", "box"), ("DISCARD", "box"),  # not the bowl again: the box goes
                    ("GRASP", "bowl"), ("PLACE", "bowl"),  # home, off the cube's goal
                    ("GRASP", "cube"), ("PLACE", "cube")], scene.log  # home
    assert scene._at("cube", scene.goals["cube"]) and scene._at("bowl", scene.goals["bowl"])
    assert agent.stop_reason.startswith("done"), agent.stop_reason


def test_a_neighbour_that_could_not_make_room_is_asked_again_once_it_can(monkeypatch):
    # The same episode: the mug's own goal was taken too (a lemon lay on it), so the mug had
    # nowhere to go; asked once only, it was not asked again after the lemon had gone.
    agent, scene = agent_in(monkeypatch, BoxOverTheGoalSpot, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    goals = {0: scene.target_goal.world_xy, 1: scene.box_goal.world_xy}
    grasps = []
    execute = scene.execute

    def counting(action, decision):
        grasps.append(action.kind == "GRASP" and np.hypot(action.x - 0.40, action.y + 0.15) < 0.03)
        return execute(action, decision)

    scene.execute = counting
    free = lambda: sum(grasps) >= 2  # noqa: E731  (the box's goal is free from the target's second grasp on)
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "PLACE" if seg.index == 0 or free() else "BUFFER", *goals[seg.index], 0.0, 0.9, 0.0, np.zeros(1),
        np.zeros(1)))
    monkeypatch.setattr(agent, "_buffer_spot", lambda *args, **kwargs: None)  # nowhere free
    agent.run(scene)
    done = [(kind, what) for kind, what, why, executed in scene.log if executed]
    assert done == [("GRASP", "target"), ("PLACE", "target"),  # put back; the box has nowhere to go
                    ("GRASP", "target"), ("PLACE", "target"),  # put back again; the box's goal is free now
                    ("GRASP", "box"), ("PLACE", "box"),  # home
                    ("GRASP", "target"), ("PLACE", "target")], scene.log  # home
    assert scene._at("target", scene.target_goal) and scene._at("box", scene.box_goal)


def _room_asker(monkeypatch, scene_class):
    """The agent on `scene_class` (the target goal:0, the box goal:1) and `ask(memory)`: the
    neighbour it would ask to make room at the target's goal spot under that memory."""
    agent, scene = agent_in(monkeypatch, scene_class, GraspThenPush(), "PLACE", place_xy=(0.55, 0.10))
    nxt = agent._nxt = scene.next_object()
    segments = {s.index: s for s in nxt.current_segments}
    keys = {0: "goal:0", 1: "goal:1"}

    def ask(memory):
        return agent._neighbour_in_the_way("goal:0", scene.target_goal.mask, 0.06, 0, segments, keys, memory,
                                           near=agent_module.ROOM_REACH)

    return agent, ask


def test_room_is_asked_back_of_an_object_that_made_room_only_with_their_goals_apart_and_never_twice(monkeypatch):
    # Two goal spots too close for the hand to fill both would otherwise send their objects
    # aside for each other in turn until the step budget was gone.
    from tamp_rearr.policy.agent import AgentMemory

    for scene_class, goals_near in ((CrowdedGoalSpot, True), (BoxOverTheGoalSpot, False)):
        agent, ask = _room_asker(monkeypatch, scene_class)
        assert ask(AgentMemory()) == 1
        assert ask(AgentMemory(room_asked={"goal:0": {"goal:1"}})) is None  # asked once already
        # The target was asked to make room for the box: it asks the box back only where their
        # goal spots lie apart (Table 3, 20 objects, position graph, episode 15 at 1baf4ae: a
        # Rubik's cube boxed in by a sugar box it had been asked to make room for, its own goal
        # 31 cm from the box's).
        assert ask(AgentMemory(room_asked={"goal:1": {"goal:0"}})) == (None if goals_near else 1), scene_class


def test_a_neighbour_moved_aside_for_an_object_that_has_moved_since_may_be_asked_for_room(monkeypatch):
    # Table 3, 10 objects, unsequenced, episode 7 at 835c076: a mustard bottle moved to its
    # goal to make room for a cup stayed "aside" after the cup had gone home (an object at its
    # goal is never considered, so its wait never ended), and was never asked to make room for
    # a sugar box refused at its goal beside it. Aside while the one it made room for has not
    # moved, it is not asked; once that one has moved, or run out of attempts, it may be.
    from tamp_rearr.policy.agent import MAX_ATTEMPTS_PER_OBJECT, AgentMemory

    agent, ask = _room_asker(monkeypatch, BoxOverTheGoalSpot)
    aside = lambda: AgentMemory(aside_for={"goal:1": ("goal:2", 1)}, attempts={"goal:2": 1})  # noqa: E731
    agent._moved = {"goal:2": 1}
    assert ask(aside()) is None  # still waits for goal:2
    agent._moved = {"goal:2": 2}
    assert ask(aside()) == 1  # goal:2 has moved since
    agent._moved = {"goal:2": 1}
    memory = aside()
    memory.attempts["goal:2"] = MAX_ATTEMPTS_PER_OBJECT
    assert ask(memory) == 1  # goal:2 is out of attempts


def _bar_agent(monkeypatch):
    """The agent with a 20 cm bar on an otherwise empty table, grasped 7 cm off its centre
    (at its handle), and an empty goal image; the test fills the goal image."""
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    bar = _bar(agent.grid, 0, 0.45, -0.15, (200.0, 40.0, 40.0))
    grasp = Proposal("GRASP", 0.38, -0.15, 0.02, 0.0, "scripted")
    net_hm = SimpleNamespace(height=np.zeros(agent.net_grid.shape, np.float32))
    net_hm.height[agent_module.downsample_mask(bar.mask, 2, agent.net_grid.shape)] = 0.03
    _set_goal_image(agent, np.zeros(agent.net_grid.shape, bool))
    return agent, bar, grasp, net_hm


def _set_goal_image(agent, occupied, height=0.03):
    """The goal image the agent compares with: `occupied` net-grid cells, `height` m tall."""
    agent._goal_occupied = occupied
    agent._goal_height = np.where(occupied, height, 0.0).astype(np.float32)


def _bar_cells_at(agent, bar, grasp, spot):
    """The net-grid cells the bar covers set down with the TCP at `spot`, unturned."""
    rows, cols = np.nonzero(agent_module.downsample_mask(bar.mask, 2, agent.net_grid.shape))
    xs, ys = agent.net_grid.to_world(rows, cols)
    return agent.net_grid.to_cell(xs - grasp.x + spot[0], ys - grasp.y + spot[1])


def test_a_long_object_is_buffered_where_its_own_outline_fits_between_goal_objects(monkeypatch):
    # Table 3 (10 goal objects) at 36cf1b6: the buffer spot had to clear a disc about the
    # grasp point reaching the object's far end, 30 cm across for a screwdriver held by its
    # handle; no spot was ever free, and the screwdriver was put back five times, or binned.
    agent, bar, grasp, net_hm = _bar_agent(monkeypatch)
    gx, gy = agent.net_grid.to_world(*np.indices(agent.net_grid.shape))
    corridor = (gy > 0.05) & (gy < 0.23)  # 18 cm free across the table (the jaw opens to 12.4 cm)
    _set_goal_image(agent, ~corridor)
    spot = agent._buffer_spot(net_hm, bar, grasp)
    assert spot is not None
    rows, cols = _bar_cells_at(agent, bar, grasp, spot)
    assert corridor[rows, cols].all()
    assert abs(spot[1] - 0.14) < 0.02  # the middle of the corridor keeps the clearance both sides
    # An occupant cleared from a goal spot is not set back on it, even where it is the only room.
    fx, fy = agent.grid.to_world(*np.indices(agent.grid.shape))
    spot = agent._buffer_spot(net_hm, bar, grasp, keep_off=(fy > 0.03) & (fy < 0.25))
    rows, cols = _bar_cells_at(agent, bar, grasp, spot)
    assert not corridor[rows, cols].any()


def test_a_buffer_spot_keeps_the_hands_body_off_a_tall_neighbour_but_not_off_a_low_one(monkeypatch):
    # Table 3, 10 objects, episode 2 (replayed at 5ce7bdd): the buffer spot cleared the
    # screwdriver's outline and fingers, but the hand's body met a neighbour on the way down.
    agent, bar, grasp, net_hm = _bar_agent(monkeypatch)
    gx, gy = agent.net_grid.to_world(*np.indices(agent.net_grid.shape))
    block = (gy > -0.07) & (gy < -0.05) & (gx > 0.30) & (gx < 0.46)  # 8-10 cm beside the jaw's line
    assert agent._buffer_spot(net_hm, bar, grasp) == pytest.approx((0.38, -0.15))  # where it lies
    net_hm.height[block] = 0.03  # under the hand's underside (3.7 cm above the TCP at 2 cm)
    assert agent._buffer_spot(net_hm, bar, grasp) == pytest.approx((0.38, -0.15))
    net_hm.height[block] = 0.15
    x, y = agent._buffer_spot(net_hm, bar, grasp)
    assert y < -0.07 - agent_module.HAND_HALF_LENGTH  # the hand's far end clears the block


def test_a_buffer_spot_keeps_the_hands_body_off_where_a_tall_goal_object_will_stand(monkeypatch):
    # Table 3, 20 objects, graph none, episode 1 at 534ed6c: a Rubik's cube was buffered
    # 1.6 cm from the sugar box's goal footprint; once the box stood there the hand met
    # it at both of the cube's axes, and the cube was never grasped again.
    agent, bar, grasp, net_hm = _bar_agent(monkeypatch)
    gx, gy = agent.net_grid.to_world(*np.indices(agent.net_grid.shape))
    block = (gy > -0.052) & (gy < -0.032) & (gx > 0.30) & (gx < 0.46)  # 9.8-11.8 cm beside the jaw's line
    _set_goal_image(agent, block, height=0.03)  # a low goal object: the hand passes over it
    assert agent._buffer_spot(net_hm, bar, grasp) == pytest.approx((0.38, -0.15))
    _set_goal_image(agent, block, height=0.15)
    x, y = agent._buffer_spot(net_hm, bar, grasp)
    assert y < -0.052 - agent_module.HAND_HALF_LENGTH  # the hand's far end clears the box to come
    # Where tall goal objects leave the hand no room anywhere, the spot is chosen as before,
    # clear of what stands on the table now.
    corridor = (gy > 0.05) & (gy < 0.23)  # 18 cm: narrower than the hand's 21 cm
    _set_goal_image(agent, ~corridor, height=0.15)
    spot = agent._buffer_spot(net_hm, bar, grasp)
    assert spot is not None
    rows, cols = _bar_cells_at(agent, bar, grasp, spot)
    assert corridor[rows, cols].all()


def test_a_buffer_spot_leaves_the_fingers_room_beside_a_goal_objects_footprint(monkeypatch):
    # Table 3, 20 objects, accessibility graph, episode 1 at 534ed6c: a cube and a pudding box
    # buffered 1.5 cm from a lying sugar box's goal footprint left the hand no room to set the
    # box down there, at any yaw.
    agent, bar, grasp, net_hm = _bar_agent(monkeypatch)
    gx, gy = agent.net_grid.to_world(*np.indices(agent.net_grid.shape))
    finger_edge = grasp.y + agent_module.FINGER_TO  # the open fingers' outer edge, at yaw 0
    def goal_beside(gap):
        return (gy > finger_edge + gap) & (gy < finger_edge + gap + 0.05) & (gx > 0.30) & (gx < 0.46)
    _set_goal_image(agent, goal_beside(0.04))  # room enough: where it lies
    assert agent._buffer_spot(net_hm, bar, grasp) == pytest.approx((0.38, -0.15))
    _set_goal_image(agent, goal_beside(0.02))  # 2 cm: clear by BUFFER_CLEARANCE, not by the room
    x, y = agent._buffer_spot(net_hm, bar, grasp)
    assert finger_edge + 0.02 - (y + agent_module.FINGER_TO) >= 0.03 - 0.004  # 3 cm of room for the fingers
    assert abs(x - 0.38) < 0.01  # the nearest such spot: a step aside
    # With no room anywhere, the spot keeps BUFFER_CLEARANCE, as before.
    corridor = (gy > 0.05) & (gy < 0.23)  # 18 cm across
    _set_goal_image(agent, ~corridor)
    full = agent._buffer_spot(net_hm, bar, grasp)
    assert full is not None and 0.05 + 0.015 <= full[1] - agent_module.FINGER_TO + 0.004


def test_the_floor_of_a_bowl_is_not_free_table_for_setting_an_object_down(monkeypatch):
    # A bowl's floor is barely higher than the table: a pear's goal inside a bowl looked free,
    # the pear was set down in it, and then no grasp of the bowl could clear the pear (Table 3,
    # 20 objects, position graph, episode 3). Inside another object's segment is taken.
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    grid, net = agent.grid, agent.net_grid
    box = _segment(grid, 0, 0.45, -0.10, (200.0, 40.0, 40.0))  # 3.2 cm square, held at its centre
    grasp = Proposal("GRASP", 0.45, -0.10, 0.02, 0.0, "scripted")
    fx, fy = grid.to_world(*np.indices(grid.shape))
    bowl_mask = np.hypot(fx - 0.45, fy + 0.10) < 0.11  # a 22 cm bowl; the box lies on its floor
    bowl = replace(box, index=1, mask=bowl_mask, area=int(bowl_mask.sum()))
    gx, gy = net.to_world(*np.indices(net.shape))
    net_hm = SimpleNamespace(height=np.zeros(net.shape, np.float32))
    r = np.hypot(gx - 0.45, gy + 0.10)
    net_hm.height[r < 0.11] = 0.004  # the floor, under MIN_HEIGHT
    net_hm.height[(r >= 0.10) & (r < 0.11)] = 0.05  # the wall
    net_hm.height[agent_module.downsample_mask(box.mask, 2, net.shape)] = 0.03
    _set_goal_image(agent, np.zeros(net.shape, bool))
    agent._nxt = SimpleNamespace(current_segments=[box, bowl])
    x, y = agent._buffer_spot(net_hm, box, grasp)
    assert np.hypot(x - 0.45, y + 0.10) > 0.11 + 0.016  # outside the bowl, the box clear of its rim
    agent._nxt = SimpleNamespace(current_segments=[box])  # without the bowl's segment: where it lies
    assert agent._buffer_spot(net_hm, box, grasp) == pytest.approx((0.45, -0.10), abs=0.005)


def test_with_no_spot_clear_of_the_goal_image_a_buffer_covers_as_little_of_it_as_it_can(monkeypatch):
    agent, bar, grasp, net_hm = _bar_agent(monkeypatch)
    gx, gy = agent.net_grid.to_world(*np.indices(agent.net_grid.shape))
    hole = (np.abs(gx - 0.55) < 0.06) & (np.abs(gy - 0.15) < 0.04)  # 12 cm of a 20 cm bar fit here
    _set_goal_image(agent, ~hole)
    spot = agent._buffer_spot(net_hm, bar, grasp)
    assert spot is not None
    rows, cols = _bar_cells_at(agent, bar, grasp, spot)
    covered = int(agent._goal_occupied[rows, cols].sum())
    assert covered < 0.5 * len(rows)  # most of the bar lies in the hole
    net_hm.height[:] = 0.05  # the table itself full: nowhere to set it down
    assert agent._buffer_spot(net_hm, bar, grasp) is None


def test_a_screwdriver_turned_at_its_goal_turns_about_the_middle_of_its_outline_not_its_centroid(monkeypatch):
    # Table 3, 10 objects, episode 0 (replayed at 5ce7bdd): a flat screwdriver placed turned by
    # 45 degrees about its seen centroid, which its wide handle pulls 3.4 cm from the middle,
    # was left 5.1 cm from its goal (the tolerance is 5).
    agent, scene = scripted_agent(monkeypatch, "PLACE")
    grid = agent.grid
    tool = _bar(grid, 0, 0.45, -0.15, (200.0, 40.0, 40.0), half_width=0.004)  # the shaft, 21 cm long
    mask = tool.mask.copy()
    r, c = grid.to_cell(0.40, -0.15)
    mask[r - 8:r + 8, c - 22:c + 22] = True  # the handle, 3.2 x 9 cm, at one end
    rows, cols = np.nonzero(mask)
    cx, cy = grid.to_world(rows.mean(), cols.mean())
    tool = replace(tool, mask=mask, world_xy=(float(cx), float(cy)), angle=0.0)
    middle = outline_centre(tool, grid)
    assert np.hypot(*(middle - (cx, cy))) > 0.02 and np.hypot(*(middle - (0.45, -0.15))) < 0.005
    grasp = Proposal("GRASP", 0.40, -0.15, 0.02, 0.0, "scripted")  # at the handle
    home = PlaceDecision("PLACE", 0.30, 0.10, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1))
    monkeypatch.setattr(agent, "_buffer_spot", lambda net_hm, seg, grasp, **kw: None)
    plan = agent._held_plan(home, grasp, None, tool)

    def lands(then):  # where the outline's middle lands
        _, x, y, jaw = then
        return np.array([x, y]) + agent_module._turned_offset(tool, grasp, jaw - grasp.theta, about=middle)

    turned = [then for kind, then in plan if kind == "PLACE_TURNED"]
    assert len(turned) == len(agent_module.PLACE_TURNS_DEG)
    for then in turned:
        assert np.linalg.norm(lands(then) - lands(plan[0][1])) < 1e-9


class BesideAHomeNeighbour(ScriptedScene):
    """The placer finds the target's goal spot occupied, but what lies there is a goal object
    at its own goal beside it, 3.5 cm off the spot's centre."""

    def __init__(self, grid, **kwargs):
        super().__init__(grid, **kwargs)
        self.occupant = _segment(grid, 1, 0.585, 0.10, (40.0, 40.0, 200.0))
        self.occupant_goal = _segment(grid, 1, 0.585, 0.10, (40.0, 40.0, 200.0))

    def next_object(self, *args, **kwargs):
        return NextObject(chosen=None if self.done else 0, mask=self.target.mask,
                          current_segments=[self.target, self.occupant], goal_segments=[self.goal, self.occupant_goal],
                          goal_of={0: 0, 1: 1}, at_goal={1}, scores={0: 0.9}, heightmap="heightmap")


def test_a_goal_spot_taken_only_by_a_goal_object_at_its_own_goal_is_placed_on_not_cleared(monkeypatch):
    # Table 3, 20 objects, position graph, episode 0 (replayed at 3930526): an object at its
    # goal beside another's was taken for the occupant of that goal spot, picked up and put
    # back at its own goal four times, then pushed off it, and the episode was lost.
    agent, scene = agent_in(monkeypatch, BesideAHomeNeighbour, GraspThenPush(), "BUFFER")
    agent.run(scene)
    done = [(kind, what, why) for kind, what, why, executed, _ in scene.log if executed]
    assert done[0] == ("GRASP", "target", None), scene.log
    assert done[1][0] == "PLACE" and done[1][2] == "goal spot free: place it", scene.log
    assert not any(e[:2] in (("GRASP", "occupant"), ("PUSH", "occupant")) for e in done)
    assert scene.done and agent.stop_reason.startswith("done")


class ThinObjectAcrossTheGoal(StillImages):
    """A target whose goal spot a non-target lies across, covering 8 % of the target's
    footprint there (the placer sees the spot free): a placement there rests on it, 4.5 cm off
    the goal, until the non-target has gone to the bin. Log entries: (kind, what, executed)."""

    def __init__(self, grid):
        self.grid = grid
        self.target = _segment(grid, 0, 0.40, -0.15, (200.0, 40.0, 40.0))
        self.across = _segment(grid, 1, 0.55, 0.10, (40.0, 40.0, 200.0))
        self.goal = _segment(grid, 0, 0.55, 0.10, (200.0, 40.0, 40.0))
        self.log, self.holding, self.gone, self.done = [], None, False, False

    @property
    def budget_left(self):
        return 30 - sum(1 for e in self.log if e[2])

    def _near(self, action, seg):
        return np.hypot(action.x - seg.world_xy[0], action.y - seg.world_xy[1]) < 0.03

    def execute(self, action, decision):
        what = None
        if action.kind == "GRASP":
            what = "across" if not self.gone and self._near(action, self.across) else \
                "target" if self._near(action, self.target) else None
            self.holding = what
        elif action.kind == "PLACE":
            what, self.holding = self.holding, None
            if self.gone:
                self.done = True
            else:  # on the object lying across the spot: off the goal
                self.target = _segment(self.grid, 0, action.x + 0.045, action.y, (200.0, 40.0, 40.0))
        elif action.kind == "DISCARD":
            what, self.holding = self.holding, None
            self.gone |= what == "across"
        self.log.append((action.kind, what, True))
        return SimpleNamespace(executed=True, success=what is not None, decision=decision)

    def next_object(self, *args, **kwargs):
        segments = [self.target] + ([] if self.gone else [self.across])
        return NextObject(chosen=None if self.done else 0, mask=self.target.mask, current_segments=segments,
                          goal_segments=[self.goal], goal_of={s.index: (0 if s.index == 0 else None) for s in segments},
                          scores={s.index: 0.9 - 0.4 * s.index for s in segments}, heightmap="heightmap")

    def place_decision(self, net_hm, seg, grasp, goal=None, in_goal=True):
        if not in_goal:
            return PlaceDecision("BIN", 0.6, 0.3, 0.0, 0.1, 0.0, np.zeros(1), np.zeros(1))
        overlap = 0.0 if self.gone else 0.08
        return PlaceDecision("PLACE", 0.55, 0.10, 0.0, 0.9, overlap, np.zeros(1), np.zeros(1))


def test_a_goal_spot_a_placement_rested_on_something_at_is_cleared_before_the_next(monkeypatch):
    # Table 3, 20 objects, no graph, episode 1 at b9beea1: a flat screwdriver was placed five
    # times on the Phillips screwdriver lying across its goal (5-9 % of its footprint there),
    # rested on it 3.5 cm off each time, and the episode was lost.
    agent, scene = agent_in(monkeypatch, ThinObjectAcrossTheGoal, GraspThenPush(), "PLACE")
    monkeypatch.setattr(agent, "_place_decision", scene.place_decision)
    agent.run(scene)
    done = [(kind, what) for kind, what, executed in scene.log if executed]
    assert done[:2] == [("GRASP", "target"), ("PLACE", "target")], scene.log  # the spot looks free
    assert done[2] == ("GRASP", "across"), scene.log  # then what it rested on goes first
    assert ("DISCARD", "across") in done and done[-2:] == [("GRASP", "target"), ("PLACE", "target")], scene.log
    assert scene.done and agent.stop_reason.startswith("done"), agent.stop_reason


class _ProppedBox(StillImages):
    """A box propped on a screwdriver that sequencing picks first. A grasp of the screwdriver
    with the box on it is refused (as the motion layer does), naming where the box is, unless
    the action says to lift it anyway. Log entries: (kind, what, executed, disturb)."""

    def __init__(self, grid):
        self.grid = grid
        self.screwdriver = _segment(grid, 0, 0.40, -0.15, (200.0, 40.0, 40.0))
        self.box = _segment(grid, 1, 0.40, -0.05, (40.0, 40.0, 200.0))
        self.log, self.holding = [], None

    @property
    def budget_left(self):
        return 30 - sum(1 for e in self.log if e[2])

    def _grasp(self, action, decision, screwdriver_there: bool, box_on_it: bool):
        """(what the jaw would take, whether the grasp executes); a refusal goes into `decision`."""
        near = lambda seg: np.hypot(action.x - seg.world_xy[0], action.y - seg.world_xy[1]) < 0.03  # noqa: E731
        what = "screwdriver" if screwdriver_there and near(self.screwdriver) else "box" if near(self.box) else None
        if what == "screwdriver" and box_on_it and not action.disturb:
            decision["rests_on_it"] = [list(self.box.world_xy)]
            return what, False
        return what, True

    def _logged(self, action, what, executed, decision):
        self.log.append((action.kind, what, executed, action.kind == "GRASP" and action.disturb))
        return SimpleNamespace(executed=executed, success=executed, decision=decision)


class ProppedOnTheSequencedOne(_ProppedBox):
    """Two non-targets, the box propped on the screwdriver; `box_graspable=False`: no grasp of
    the box can be planned."""

    def __init__(self, grid, box_graspable=True):
        super().__init__(grid)
        self.box_graspable = box_graspable
        self.gone = set()

    def execute(self, action, decision):
        what, executed, decision = self.holding, True, dict(decision)
        if action.kind == "GRASP":
            what, executed = self._grasp(action, decision, True, "box" not in self.gone)
            executed = executed and not (what == "box" and not self.box_graspable)
            self.holding = what if executed else None
        elif action.kind == "DISCARD":
            self.gone.add(self.holding)
            self.holding = None
        return self._logged(action, what, executed, decision)

    def next_object(self, *args, **kwargs):
        segments = [s for s, n in ((self.screwdriver, "screwdriver"), (self.box, "box")) if n not in self.gone]
        scores = {s.index: 0.9 - 0.4 * s.index for s in segments}
        return NextObject(chosen=min(scores) if scores else None, mask=None, current_segments=segments,
                          goal_segments=[], goal_of={}, scores=scores, heightmap="heightmap")


def test_an_object_resting_on_the_sequenced_one_is_taken_off_it_first(monkeypatch):
    # Table 3, 20 objects, episode 0 (position and accessibility graphs, replayed at 35b8c58):
    # a pudding box propped on a flat screwdriver's end fell flat when the screwdriver was
    # lifted and, lying flat, was wider than the jaw. The grasp is refused while the box rests
    # on it; the box goes first, then the screwdriver, without being told to disturb anything.
    agent, scene = agent_in(monkeypatch, ProppedOnTheSequencedOne, GraspThenPush(), "BIN", place_xy=(0.0, 0.0))
    agent.run(scene)
    assert scene.log == [("GRASP", "screwdriver", False, False), ("GRASP", "box", True, False),
                         ("DISCARD", "box", True, False), ("GRASP", "screwdriver", True, False),
                         ("DISCARD", "screwdriver", True, False)], scene.log
    assert agent.trace[1].record.decision["why"].startswith("take it off")
    assert agent.stop_reason.startswith("done")


def test_an_object_under_one_that_cannot_be_taken_off_is_lifted_anyway(monkeypatch):
    agent, scene = agent_in(monkeypatch, ProppedOnTheSequencedOne, GraspsThenPushes(), "BIN", place_xy=(0.0, 0.0),
                            box_graspable=False)
    agent.run(scene)
    executed = [e for e in scene.log if e[2]]
    # The box was asked to come off once; none of its grasps could be planned, so the
    # screwdriver was lifted with the box on it rather than left on the table.
    assert ("GRASP", "box", False, False) in scene.log
    assert executed[:2] == [("GRASP", "screwdriver", True, True), ("DISCARD", "screwdriver", True, False)], scene.log
    assert "screwdriver" in scene.gone



class ProppedGoalObject(_ProppedBox):
    """The box propped on the screwdriver is a goal object with its goal at `goal_xy`, and the
    screwdriver goes to the bin. Set down where it stood, the box rests on the screwdriver
    again."""

    def __init__(self, grid, goal_xy=(0.40, -0.05)):
        super().__init__(grid)
        self.box_goal = _segment(grid, 0, *goal_xy, (40.0, 40.0, 200.0))
        self.on_screwdriver, self.binned, self.placed = True, False, []

    def execute(self, action, decision):
        what, executed, decision = self.holding, True, dict(decision)
        if action.kind == "GRASP":
            what, executed = self._grasp(action, decision, not self.binned, self.on_screwdriver)
            self.holding = what if executed else None
        elif action.kind == "PLACE" and self.holding == "box":
            self.placed.append((action.x, action.y))
            self.box = _segment(self.grid, 1, action.x, action.y, (40.0, 40.0, 200.0))
            self.on_screwdriver = not self.binned and np.hypot(action.x - 0.40, action.y + 0.05) < 0.03
            self.holding = None
        elif action.kind == "DISCARD":
            self.binned |= self.holding == "screwdriver"
            self.holding = None
        return self._logged(action, what, executed, decision)

    def home(self):
        return np.hypot(*np.subtract(self.box.world_xy, self.box_goal.world_xy)) < 0.01

    def next_object(self, *args, **kwargs):
        segments = ([] if self.binned else [self.screwdriver]) + [self.box]
        scores = {s.index: 0.9 - 0.4 * s.index for s in segments if not (s.index == 1 and self.home())}
        return NextObject(chosen=min(scores) if scores else None, mask=None, current_segments=segments,
                          goal_segments=[self.box_goal], goal_of={0: None, 1: 0},
                          at_goal={1} if self.home() else set(), scores=scores, heightmap="heightmap")


@pytest.mark.parametrize("goal_xy, aside", [((0.40, -0.05), True), ((0.40, 0.20), False)],
                         ids=["goal where it stands", "goal well away"])
def test_an_object_taken_off_another_goes_to_its_goal_only_if_that_is_not_back_on_it(monkeypatch, goal_xy, aside):
    # Replayed from Table 3, 20 objects, episode 0 at 645f86e's first version: the pudding box,
    # taken off the screwdriver first, was placed at its goal, which was where it stood: back
    # on the screwdriver. Now it goes to a buffer spot well away from the screwdriver, waits
    # there until the screwdriver has gone, and then goes home.
    agent, scene = agent_in(monkeypatch, ProppedGoalObject, GraspThenPush(), "PLACE", place_xy=goal_xy,
                            goal_xy=goal_xy)
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BIN" if seg.index == 0 else "PLACE", *goal_xy, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    executed = [(kind, what) for kind, what, done, _ in scene.log if done]
    first = scene.placed[0]
    if aside:
        assert np.hypot(first[0] - 0.40, first[1] + 0.15) >= agent_module.MAKE_ROOM_CLEAR - 0.01
        assert executed == [("GRASP", "box"), ("PLACE", "box"), ("GRASP", "screwdriver"),
                            ("DISCARD", "screwdriver"), ("GRASP", "box"), ("PLACE", "box")], scene.log
    else:
        assert first == pytest.approx(goal_xy)
        assert executed == [("GRASP", "box"), ("PLACE", "box"), ("GRASP", "screwdriver"),
                            ("DISCARD", "screwdriver")], scene.log
    assert not any(disturb for *_, disturb in scene.log)  # the screwdriver was never lifted from under it
    assert scene.binned and scene.home() and agent.stop_reason.startswith("done")


class TallBesideLow(StillImages):
    """Two goal objects, both away from their goals: a tall bottle (sequenced first) whose goal
    spot lies `gap` beside a flat screwdriver's (each spot 3.2 cm square)."""

    def __init__(self, grid, gap=0.028):
        self.grid = grid
        self.segs = {0: replace(_segment(grid, 0, 0.40, -0.15, (200.0, 200.0, 40.0)), max_height=0.19),
                     1: replace(_segment(grid, 1, 0.55, -0.15, (40.0, 40.0, 200.0)), max_height=0.025)}
        self.goals = [replace(_segment(grid, 0, 0.40, 0.10, (200.0, 200.0, 40.0)), max_height=0.19),
                      replace(_segment(grid, 1, 0.40, 0.10 + 0.032 + gap, (40.0, 40.0, 200.0)), max_height=0.025)]
        self.log, self.holding = [], None

    @property
    def budget_left(self):
        return 30 - sum(1 for e in self.log if e[2])

    def execute(self, action, decision):
        near = lambda seg: np.hypot(action.x - seg.world_xy[0], action.y - seg.world_xy[1]) < 0.03  # noqa: E731
        names = {0: "bottle", 1: "screwdriver"}
        what = self.holding
        if action.kind == "GRASP":
            what = self.holding = next((names[i] for i, s in self.segs.items() if near(s)), None)
        elif action.kind == "PLACE":
            i = next(i for i, n in names.items() if n == what)
            self.segs[i] = replace(self.goals[i], index=i)
            self.holding = None
        self.log.append((action.kind, what, True))
        return SimpleNamespace(executed=True, success=True, decision=decision)

    def next_object(self, *args, **kwargs):
        home = {i for i, s in self.segs.items() if s.world_xy == self.goals[i].world_xy}
        scores = {i: 0.9 - 0.4 * i for i in self.segs if i not in home}
        return NextObject(chosen=min(scores) if scores else None, mask=None, current_segments=list(self.segs.values()),
                          goal_segments=self.goals, goal_of={0: 0, 1: 1}, at_goal=home, scores=scores,
                          heightmap="heightmap")


@pytest.mark.parametrize("gap, low_first", [(0.028, True), (0.12, False)], ids=["spots 2.8 cm apart", "12 cm apart"])
def test_a_tall_object_whose_goal_stands_beside_a_lower_ones_goal_waits_for_it(monkeypatch, gap, low_first):
    # Table 3, 10 objects, no graph, episode 0: a mustard bottle placed first at its goal, 6.5 cm
    # from a flat screwdriver's, left no placement of the screwdriver there that the planner
    # could find (the hand met the bottle); the screwdriver ended 8.8 cm off.
    agent, scene = agent_in(monkeypatch, TallBesideLow, GraspThenPush(), "PLACE", place_xy=(0.0, 0.0), gap=gap)
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "PLACE", *scene.goals[seg.index].world_xy, 0.0, 0.9, 0.0, np.zeros(1), np.zeros(1)))
    agent.run(scene)
    first = ["screwdriver", "bottle"] if low_first else ["bottle", "screwdriver"]
    assert [(k, w) for k, w, _ in scene.log] == [("GRASP", first[0]), ("PLACE", first[0]),
                                                ("GRASP", first[1]), ("PLACE", first[1])], scene.log
    assert agent.stop_reason.startswith("done")


def test_an_object_resting_on_another_is_asked_to_come_off_it_at_most_twice(monkeypatch):
    # Once was too few: a pudding box set aside came back onto the screwdriver while the
    # screwdriver's grasps were blocked, and the screwdriver was then lifted with the box on it.
    agent, scene = agent_in(monkeypatch, ProppedOnTheSequencedOne, GraspThenPush(), "BIN", place_xy=(0.0, 0.0))
    memory = agent_module.AgentMemory()
    segments = {0: scene.screwdriver, 1: scene.box}
    keys = {0: "below", 1: "on top"}
    for _ in range(agent_module.MAX_LIFT_OFF_ASKS):
        assert agent._resting_on_it([scene.box.world_xy], segments, 0, keys, "below", memory) == 1
        memory.lift_off_asks[("below", "on top")] = memory.lift_off_asks.get(("below", "on top"), 0) + 1
    assert agent._resting_on_it([scene.box.world_xy], segments, 0, keys, "below", memory) is None
    assert agent._resting_on_it([scene.screwdriver.world_xy], segments, 0, keys, "below", memory) is None  # its own


class TallAndOffItsGoal(LandsOffItsGoal):
    """A bottle standing 19 cm tall that lands 3 cm off its goal however it is placed."""

    def __init__(self, grid):
        super().__init__(grid)
        self.mug = replace(self.mug, max_height=0.19)

    def execute(self, action, decision):
        record = super().execute(action, decision)
        self.mug = replace(self.mug, max_height=0.19)
        return record


def test_a_tall_goal_object_just_off_its_goal_is_not_taken_again_even_by_its_middle(monkeypatch):
    # Table 3, 10 objects, no graph, episode 0, replayed at 2a24fc3: a mustard bottle placed at
    # its goal and taken again to refine that toppled as it was set down and ended 5.1 cm off.
    agent, scene = agent_in(monkeypatch, TallAndOffItsGoal, GraspsOffCentre(0.0), "PLACE", place_xy=(0.55, 0.10))
    agent.run(scene)
    assert [kind for kind, _ in scene.log] == ["GRASP", "PLACE"]
    assert agent.stop_reason.startswith("done")


class PushesTheScrewdriver:
    """Pushes the screwdriver (segment 0), grasps anything else."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        kind = "PUSH" if seg.index == 0 and force != "GRASP" else "GRASP"
        return Proposal(kind, seg.world_xy[0], seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": kind}


class PushedWithTheBoxOnIt(ProppedOnTheSequencedOne):
    """ProppedOnTheSequencedOne where a push of the screwdriver with the box on it is refused
    (as the motion layer does), naming where the box is, unless the action says to push anyway."""

    def execute(self, action, decision):
        if action.kind != "PUSH":
            return super().execute(action, decision)
        decision = dict(decision)
        refused = "box" not in self.gone and not action.disturb
        if refused:
            decision["rests_on_it"] = [list(self.box.world_xy)]
        return self._logged(action, "screwdriver", not refused, decision)


def test_an_object_resting_on_one_the_agent_would_push_is_taken_off_it_first(monkeypatch):
    # A push slides its object out from under what rests on it as a lift does (the pudding box
    # propped on the flat screwdriver's end): refused, and the box goes first.
    agent, scene = agent_in(monkeypatch, PushedWithTheBoxOnIt, PushesTheScrewdriver(), "BIN", place_xy=(0.0, 0.0))
    agent.run(scene)
    assert scene.log[:4] == [("PUSH", "screwdriver", False, False), ("GRASP", "box", True, False),
                             ("DISCARD", "box", True, False), ("PUSH", "screwdriver", True, False)], scene.log
    assert agent.trace[1].record.decision["why"].startswith("take it off")


class BoxAtTheEdge(StillImages):
    """A non-target that no grasp holds where it stands: the selector's best push (along +x)
    runs into the table's edge and changes nothing; the push along +y moves it clear, and
    then a grasp lifts it."""

    def __init__(self, grid):
        self.grid = grid
        self.box = _segment(grid, 0, 0.60, 0.0, (200.0, 120.0, 40.0))
        self.log, self.holding, self.moved, self.gone = [], False, False, False

    @property
    def budget_left(self):
        return 30 - sum(1 for e in self.log if e[2])

    def execute(self, action, decision):
        success = True
        if action.kind == "PUSH":
            success = abs(np.sin(action.theta)) > 0.5  # along +x it meets the edge: nothing moves
            self.moved |= success
        elif action.kind == "GRASP":
            success = self.holding = self.moved
        elif action.kind == "DISCARD":
            self.holding, self.gone = False, True
        self.log.append((action.kind, round(float(action.theta), 2) if action.kind == "PUSH" else None, True, success))
        return SimpleNamespace(executed=True, success=success, decision=decision)

    def next_object(self, *args, **kwargs):
        seg = replace(self.box, world_xy=(0.60, 0.10)) if self.moved else self.box
        return NextObject(chosen=None if self.gone else 0, mask=seg.mask, current_segments=[] if self.gone else [seg],
                          goal_segments=[], goal_of={}, scores={} if self.gone else {0: 0.9}, heightmap="heightmap")


class BestPushNotFailedYet:
    """Like the Q-map selector: grasps only a box that has moved, else the best push (+x, then
    +y) not among the object's failed pushes."""

    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        x, y = seg.world_xy
        if y > 0.05 and force != "PUSH":
            return Proposal("GRASP", x, y, 0.03, 0.0, "scripted"), {"proposal": "GRASP"}
        for theta in (0.0, np.pi / 2):
            if (x, y, theta) not in history.failed_pushes:
                return Proposal("PUSH", x, y, 0.0, theta, "scripted"), {"proposal": "PUSH"}
        return None, {"proposal": "nothing to push"}


def test_a_push_that_changed_nothing_is_not_made_again_on_the_same_scene(monkeypatch):
    agent, scene = agent_in(monkeypatch, BoxAtTheEdge, BestPushNotFailedYet(), "BIN", place_xy=(0.0, 0.0))
    agent.run(scene)
    assert [e[:2] for e in scene.log] == [("PUSH", 0.0), ("PUSH", 1.57), ("GRASP", None), ("DISCARD", None)], \
        scene.log
    assert agent.stop_reason.startswith("done"), agent.stop_reason


class PushedGoalObject(StillImages):
    """A goal object away from its goal that the selector pushes along +x from 5 cm behind it;
    the scene ends after its second look."""

    def __init__(self, grid):
        self.box = _segment(grid, 0, 0.40, -0.15, (200.0, 40.0, 40.0))  # 3.2 cm square
        self.goal = _segment(grid, 0, 0.55, 0.10, (200.0, 40.0, 40.0))
        self.log, self.holding, self.looks, self.remembered = [], False, 0, []

    @property
    def budget_left(self):
        return 10 - len(self.log)

    def execute(self, action, decision):
        self.log.append(action.kind)
        return SimpleNamespace(executed=True, success=True, decision=decision)

    def next_object(self, *args, **kwargs):
        self.looks += 1
        self.remembered.append(dict(kwargs.get("remembered") or {}))
        return NextObject(chosen=0 if self.looks < 3 else None, mask=self.box.mask, current_segments=[self.box],
                          goal_segments=[self.goal], goal_of={0: 0}, scores={0: 0.9}, heightmap="heightmap")


class PushFromBehind:
    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None, protected=None):
        return Proposal("PUSH", seg.world_xy[0] - 0.05, seg.world_xy[1], 0.0, 0.0, "scripted"), {"proposal": "PUSH"}


def test_the_goal_matching_is_told_where_a_pushed_goal_object_went(monkeypatch):
    # Table 3, 20 objects, position graph, episode 0 at 534ed6c: a box near the robot's base,
    # kept as its goal object only by where it had been seen, was pushed 10 cm, lost its goal
    # object (its remembered cell was left behind), was pushed back as an object to clear away,
    # found again, and so on until the agent gave up. The remembered cell now goes with it.
    agent, scene = agent_in(monkeypatch, PushedGoalObject, PushFromBehind(), "PLACE")
    monkeypatch.setattr(agent_module, "next_object", scene.next_object)
    agent.run(scene)
    from tamp_rearr.perception.matching import point_on

    assert scene.log[:1] == ["PUSH"], scene.log
    # Seen at the first look (the box's own cell), told at the second, after the push.
    before, after = point_on(scene.box.mask), scene.remembered[1][0]
    # The fingers start 5 cm behind the centre, 3.4 cm behind the near side, so the box goes
    # the push's length less 3.4 cm along +x.
    moved = agent.scenario.motion.push_length - (0.05 - 0.016)
    assert after[0] == before[0] and after[1] - before[1] == pytest.approx(moved / agent.grid.resolution, abs=1.01)
