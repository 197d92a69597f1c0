"""The selective rearrangement agent: the paper's three stages, from images alone.

Every step: observe; segment the current and goal images and match them (perception);
build both scene graphs and pick the next object by Algorithm 2 (graphs); choose a GRASP
or PUSH for it (the action selector); for a GRASP, ask the placer where the object goes,
from the pre-grasp image and the grasp cell, before grasping, so that the grasp's yaw
(theta or theta + pi) is chosen for a reachable placement; execute; after a successful
grasp, PLACE (the goal spot is free), BUFFER (matched, but another object sits on the goal
spot) or DISCARD (no match: not in the goal). Then replan from a fresh image.

Swaps: when the placer finds the chosen object's goal spot occupied, the agent first turns to
the occupant (the segment under the matched footprint), once; if that one is itself blocked (a
cycle), the object goes to a buffer spot (where its outline is free in the current image and
clear of every goal-image object, else covers the least of them) and comes home once its spot
is clear, which the sequencing sees as "not at its goal yet". An object whose spot stays
blocked by something no grasp moves (after two pushes of it), or whose spot is taken while no
buffer spot is free, waits until the scene changes. A
PLACE is checked against the matched goal object (its centre, and the turn by mask
registration); a PLACE turned to dodge a limit keeps off the spots of goal objects not yet
home, or the object is set aside and waits for them. An object that no grasp could reach in two
decisions in a row gets room: its nearest tall neighbour (even one at its goal) is moved to a
buffer spot and comes back once the object has moved; so does a neighbour in the way of every
placement at an object's goal. A goal object seen within 5 cm of its goal is grasped, never
pushed, and pushes of other objects keep out of it. A plan that fails before anything moves
gives way to the selector's next proposal in the same decision. The agent remembers where it
last matched or placed each goal object, and the goal matching keeps that identity where the
object's look alone would lose it (an object placed turned shows another side to the camera).
Done: the sequencing finds nothing left to move (every goal object matched within tolerance and
nothing else on the table), or the step budget (executed actions) is spent, or every object
left has had its attempts or waits. With nothing left to move but a goal object nowhere in
view, it stops and says so.

The agent sees the world only through the `Env` interface (observe, goal_observation,
execute, holding, budget_left); every decision goes into its step's `StepRecord.decision`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tamp_rearr.config import TOPPLE_HEIGHT
from tamp_rearr.graphs.sequencing import AT_GOAL_TOLERANCE, MODELS, UNSEQUENCED, make_similarity, next_object
from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
from tamp_rearr.perception.matching import point_on
from tamp_rearr.perception.registration import register
from tamp_rearr.perception.segmentation import MIN_HEIGHT, make_segmenter, outline_centre
from tamp_rearr.policy.action_selection import ObjectHistory, make_action_selector
from tamp_rearr.policy.agent_memory import AgentMemory, memory_from_json, memory_to_json
from tamp_rearr.policy.heuristic_actions import (CLOSED_JAW_HALF_WIDTH, FINGER_FROM, FINGER_HALF_WIDTH, FINGER_TO,
                                                 HAND_ABOVE_TCP, HAND_HALF_LENGTH, HAND_HALF_WIDTH, _rectangle_points,
                                                 topples_when_pushed_into)
from tamp_rearr.policy.nets import coarse_grid, downsample_mask, heightmap_channels
from tamp_rearr.policy.placer import CROP_STORE, FOOTPRINT_STORE, PlaceDecision, crop_around, load_placer
from tamp_rearr.sim.env import Action
from tamp_rearr.sim.footprint import place as place_footprint

MAX_ATTEMPTS_PER_OBJECT = 6  # grasps and pushes on one object before it is left alone
# A goal object placed at its goal this many times and seen within SETTLE_OFFSET of it is left
# there, as the oracle does: a mug placed by its rim was seen 2-3 cm off its goal's centre (its
# handle turned) after every placement, and was picked up and put back at the same spot six
# times (16-20 selective episode 3 at 6ddbc8b). SETTLE_OFFSET keeps a margin under the 5 cm
# that counts, for what the seen centres get wrong: left there when seen within 5 cm, a banana
# ended 6.1 cm off its goal and a flat screwdriver 5.0 cm (Table 3, 10 objects, position graph
# episode 1 at 35b8c58; no graph, episode 0 at 3733d4c), and both episodes were lost.
# Nor is one left there whose seen outline covers less than SETTLE_AREA of its goal object's:
# cut off by the edge of view, or lying on its side, its seen centre says little about where
# it is. A flat screwdriver tipped onto its side at the near edge, half of it seen, was taken
# for 3.3 cm off its goal and left there 7.6 cm off (Table 2, 3-7 objects, episode 14 at 4e023be;
# replayed).
MAX_GOAL_PLACEMENTS = 2
SETTLE_OFFSET = 0.035  # m
SETTLE_AREA = 0.75
SETTLE_TOLERANCE = 0.05  # m (the paper's completion tolerance)
# A goal object already placed at its goal and seen within REFINE_OFFSET of it is placed again
# only by a grasp within REFINE_OFF_CENTRE of its seen centre. Held far from its middle, an
# object pivots in the jaw and lands on its end: a banana seen just over 2 cm off its goal
# (2.06 cm in truth, within the 5 cm that counts) was taken again 5.7 cm from its middle, hung
# 42 degrees in the jaw, toppled as it was set down and ended 8.4 cm off (Table 3, 10 objects,
# position graph, episode 0 at e30363a). Left where it was, it would have counted as home.
# Nor is one standing taller than TOPPLE_HEIGHT taken again there: a mustard bottle placed at
# its goal and taken again to refine that toppled as it was set down, and ended 5.1 cm off
# (Table 3, 10 objects, no graph, episode 0, replayed at 2a24fc3).
REFINE_OFFSET = 0.035  # m
REFINE_OFF_CENTRE = 0.03  # m
# A goal placement whose footprint lay partly on another object (the placer's occupied fraction
# above PLACED_OVER_FRACTION, under its OCCUPIED_FRACTION) and did not hold, the object taken
# up again: the next goal placement that would lie on something counts the spot as occupied,
# and the occupant is cleared first. Two thin objects crossing cover little of each other's
# footprint: a flat screwdriver was placed on the Phillips one lying across its goal five times,
# at 5-9 % overlap, each time resting on it 3.5 cm off, and the episode was lost (Table 3, 20
# objects, no graph, episode 1 at b9beea1). In the records of sessions 33-34, 62 % of goal
# placements at 5-15 % overlap were taken up again, 10 % of those under 2 %.
PLACED_OVER_FRACTION = 0.02
# A goal object seen within SETTLE_TOLERANCE of its goal is grasped, never pushed (a push carries
# it 7 cm in a direction chosen for free space, not for its goal), and pushes of other objects
# keep out of it as out of those at their goal: a flat screwdriver nudged 2-3 cm off its goal
# was pushed 7.7 cm from it, and the episode was lost (16-20 swaps episode 3 at 6ddbc8b).
# `_act`'s answer when every object left is a settled goal object: the episode is done.
ALL_SETTLED = "all settled"
# Pushes spent on an occupant that grasps could not move, to free a buffered object's goal spot.
MAX_OCCUPANT_PUSHES = 2
# Proposals tried in one decision when planning fails before anything moves (an unreachable
# grasp pose): the scene is unchanged, so the next proposal needs no new image.
MAX_PLANS_PER_DECISION = 8
# Fallback turns of a goal placement that fails to plan, about the object's centre. 180 is the
# object end for end: its footprint is the goal's (for an outline symmetric about its centre)
# and the hand comes down at the other end, on the other branch of the wrist. A flat
# screwdriver whose goal yaw put the wrist at -3.1 rad (its limit is 2.9) met a neighbour at
# every other turn, and was put back five times (Table 3, 10 objects, episode 0 at 36cf1b6).
PLACE_TURNS_DEG = (-20, 20, 180, -45, 45, -90, 90)
# A turned placement must not take another goal object's spot: a banana placed turned by 45
# degrees about its centre lay across the gelatin box's goal beside it, and the box could not
# be placed at any yaw (16-20 selective episode 4 at d2bf89d). Goal spots count this far out
# (the fingers need room beside a neighbour), and a turn takes one when it puts at least
# GOAL_SPOT_INTRUSION of the object's area there beyond what the goal's own yaw does.
GOAL_SPOT_ROOM = 0.01  # m
GOAL_SPOT_INTRUSION = 1e-4  # m^2 (1 cm^2)
BUFFER_CLEARANCE = 0.015  # m between a buffered object and anything else
GOAL_HAND_ROOM = 0.03  # m between a buffered object and the goal image's objects, where a spot allows it
# Room for the hand: after this many decisions in a row in which no grasp of an object could be
# planned, its nearest neighbour in the way is moved to a buffer spot at least MAKE_ROOM_CLEAR
# from it (and OTHER_SPOT_APART from where it stood), even a goal object at its goal; it comes
# back once the object has moved. In the way:
# standing tall enough to meet the hand's body (HAND_BODY_ABOVE_TCP above the grasp, at half the
# object's height) with its outline within MAKE_ROOM_REACH of the object's, or, at any height,
# within ROOM_REACH (the fingers need room on the object's sides). A peach 3 cm from a sugar box
# placed at its goal could not be grasped at any yaw, nor pushed, and was left on the table (16-20
# selective with swaps, episode 5 at d2bf89d); a lemon beside a sugar box placed at its goal, not
# counted tall, likewise, and was left 11 cm off its own goal (16-20 selective episode 0 at
# 7520f07; read from the step log, not replayed).
MAKE_ROOM_AFTER_ROUNDS = 2
# m about the held object's footprint at a matched goal spot where its occupant is looked for:
# the margin that the 8 cm square about the TCP (which it replaces) left around a 3.2 cm object.
OCCUPANT_MARGIN = 0.024
HAND_BODY_ABOVE_TCP = 0.05  # m
MAKE_ROOM_REACH = 0.07  # m
ROOM_REACH = 0.02  # m
MAKE_ROOM_CLEAR = 0.15  # m
# Room at the goal: a goal object set aside because every placement at its goal met a neighbour
# gets room the same way, the neighbour in the way being judged against the goal spot (within
# ROOM_REACH, the held object itself would meet it going down). A banana was refused at its
# goal's yaw and all six turns between neighbours placed before it, and set aside three times
# (16-20 selective episode 4 at 6ddbc8b). Room is asked of one neighbour once per object, and
# never of one that this object made room for: two goal spots too close for the hand to fill
# both would otherwise trade places for ever.
WORKSPACE_MARGIN = 0.03  # m: buffers stay this far inside the workspace
# Where a held goal object's goal, buffer spot and pick-up spot were all refused: more buffer
# spots, each this far from those tried, the object turned by these angles from its goal yaw.
OTHER_SPOT_APART = 0.08  # m
OTHER_SPOT_TURNS = (np.pi / 2, np.pi)
# m a placement that sets an object aside, puts it back or sets it down may move sideways in
# the motion layer to keep the held object clear of a neighbour (`Action.slack`): where exactly
# it lands does not matter there, and an object that slid in the jaw as it was lifted does not
# fit back where it was (primitives.PLACE_SLACK_ROUNDS).
SET_ASIDE_SLACK = 0.015
# m a placement at the goal may move so: a centimetre off is still well within the sequencing's
# AT_GOAL_TOLERANCE, and two goal spots side by side leave no room for the usual few
# millimetres of placement error. A cup set down 0.5 cm off its goal kept a plum from its goal
# beside it; with the plum placed first (0.7 cm off its goal), the cup was refused there 32
# times in four rounds, and given up (Table 3, 10 objects, graph unsequenced, episode 5 at
# 835c076). Rebuilt, 6 mm did not clear it (the nudge needed about 6.4 mm); 1 cm did.
GOAL_PLACE_SLACK = 0.010
# An object not in the goal keeps its key across looks (`_track_keys`) while seen within this
# of where it was last seen (a push moves it `motion.push_length`, 10 cm, at most), and as
# like it as this: mean colour (RGB, 0-255) and height, which change a little as neighbours
# hide more or less of it.
TRACK_RADIUS = 0.12  # m
TRACK_COLOUR = 80.0
TRACK_HEIGHT = 0.04  # m
UNTURNED_DEG = 5.0  # a turn of a set-aside object this small is no turn (the hand keeps its yaw)
# A turn from mask registration replaces the placer's when its overlap with the goal mask is
# at least this, and better than the overlap at the placer's turn by the margin.
REGISTRATION_MIN_OVERLAP = 0.5
REGISTRATION_MARGIN = 0.15
# Objects passed over in one scene because none of their grasps could be planned, before the
# agent pushes the sequenced one instead.
MAX_GRASP_BLOCKED = 3
# m: an executed action this near an object (its grasp or place site, a push's start or end)
# may have moved the neighbours that kept its grasps from being planned: they are tried again.
REPLAN_RADIUS = 0.15
# Times an object's attempts spent being taken up and set aside again, every placement at its
# goal having met a neighbour, are given back when an action changes the scene within
# REPLAN_RADIUS of that goal spot (AgentMemory.crowded_out). An apple whose goal placements all
# met a banana and a screwdriver beside its goal spent its six attempts so, and was given up
# after both had gone to their own goals (Table 3, 20 objects, accessibility graph, episode 11
# at 1baf4ae).
MAX_CROWDED_OUT_RETURNS = 2
# Plan entries that set the held object aside away from its goal: a buffer spot, or back where
# it was picked up, keeping its clearance from the neighbours or, last before a goal object goes
# to the bin, touching them (PUT_BACK: motion.primitives.PLACE_TOUCH_ALLOWANCE).
SET_ASIDE_KINDS = ("BUFFER", "RETURN", "PUT_BACK")
# Decisions in a row that may pass objects over (give way, defer, redirect) without logging a
# step, before the agent stops: each one changes its memory, so a handful suffice unless they go
# round in a loop.
MAX_IDLE_DECISIONS = 50
# Why a neighbour is moved aside (AgentMemory.make_room): no grasp of the object beside it
# could be planned, or it rests on the object and lifting that would drop it.
ROOM_FOR_HAND, RESTS_ON_IT = "hand", "rests on it"
MAKE_ROOM_WHY = {ROOM_FOR_HAND: "move a neighbour in the hand's way aside: no grasp of the object beside it "
                                "could be planned",
                 RESTS_ON_IT: "take it off the object it rests on first: lifting that one would drop it"}
# m: an object the motion layer says rests on the one to be grasped is the segment under the
# point it names, else the nearest segment within this of it.
ON_TOP_REACH = 0.03
# Times one object may be asked to come off another before that one is lifted anyway. Once was
# not enough: a pudding box set aside from a screwdriver came back to its goal, on the
# screwdriver, while the screwdriver's grasps were blocked by a bottle; the screwdriver was then
# lifted with the box on it, and the box fell flat (Table 3, 20 objects, accessibility graph,
# episode 0 at e3eeb47).
MAX_LIFT_OFF_ASKS = 2


@dataclass
class HeldPlan:
    """What to do with the object in the hand, best first (fallbacks after a failed place)."""

    actions: list
    decision: dict
    object_key: str
    place: PlaceDecision | None = None
    # Goal indices whose spots the turned placements left out of `actions` would have taken:
    # when the object is set aside instead, it waits for them (AgentMemory.yielded).
    yields_to: frozenset = frozenset()
    room_for: str | None = None  # the key of the object this one is moved aside for
    crowded: bool = False  # a placement at the goal was refused: a neighbour in the way


@dataclass
class StepTrace:
    """One executed step with everything that decided it: the step record, the sequencing
    result (segments, graphs, scores, heightmaps) and the placer's decision with its maps."""

    record: object  # StepRecord
    sequencing: object = None  # NextObject of the observation the step was decided on
    place: PlaceDecision | None = None
    qmaps: object = None  # QChoice (the push and grasp Q-maps and the chosen cell) when Q-maps chose


class SelectiveRearrangementAgent:
    name = "agent"

    def __init__(self, scenario, models_dir: Path = MODELS, placer=None, similarity=None):
        self.scenario = scenario
        self.grid = HeightmapGrid.for_world(scenario.world)
        self.net_grid = coarse_grid(self.grid)
        self.segmenter = make_segmenter(scenario.perception.segmentation)
        self._nxt = None  # the latest look (NextObject): its segments, matching and sequencing
        self._net_hm = None  # (observation, its 4 mm heightmap): `_net_heightmap`
        self._segment_cells_of, self._segment_cells_cache = None, {}  # (`_segment_cells`)
        self._keys_of, self._keys_cache = None, {}  # the latest look's object keys (`_keyed_segments`)
        self.graph_kind = scenario.sequencing.scene_graph
        self.similarity = similarity or make_similarity(scenario.sequencing.similarity, models_dir)
        self.placer = placer or load_placer(Path(models_dir) / "placer.pt")
        self.classify_by_matching = scenario.perception.target_classification == "matching"
        self.actions = make_action_selector(scenario.perception.actions, models_dir, self.net_grid,
                                            scenario.world.fixtures_from_above(), scenario.motion)
        # The memory (`agent_memory.memory_to_json`) the next step is decided with, and one to
        # start the next episode with instead of a fresh one (`tamp-rearr from-step`).
        self.memory_before_step: dict | None = None
        self.resume_memory: dict | None = None

    # -- episode ----------------------------------------------------------------------------
    def run(self, env) -> None:
        for _ in self.episode(env):
            pass

    def episode(self, env):
        """The episode one executed action at a time: yields each step's `StepTrace` (the
        notebook steps through this; `run` just exhausts it)."""
        self.trace: list[StepTrace] = []
        self.stop_reason = "step budget spent"
        goal_obs = env.goal_observation()
        goal_cache: dict = {}
        goal_net = make_heightmap(goal_obs, self.net_grid)
        self._goal_input = heightmap_channels(goal_net.color, goal_net.height)
        self._goal_occupied = goal_net.height > MIN_HEIGHT
        self._goal_height = goal_net.height
        memory = AgentMemory()
        self._goal_spots: dict = {}  # goal index -> its spot in the goal image, widened by GOAL_SPOT_ROOM
        held: HeldPlan | None = None
        self._sites = []  # where executed actions changed the scene (x, y)
        self._site_keys = []  # the key of the object each of those actions was on (None: not known)
        self._scene_changes = 0  # executed actions that changed the scene (`_changed_the_scene`)
        self._nxt = None
        self._moved: dict = {}  # object key -> its grasps and pushes that were executed
        idle = 0  # decisions in a row that logged no step
        if self.resume_memory is not None:  # going on from a logged step (`memory_before_step`)
            memory, extra = memory_from_json(self.resume_memory)
            self._sites, self._scene_changes = list(extra["sites"]), int(extra["scene_changes"])
            self._site_keys = list(extra.get("site_keys", [None] * len(self._sites)))  # (older logs: none)
            self._moved, idle = dict(extra["moved"]), int(extra["idle"])
            self.resume_memory = None
        while env.budget_left > 0:
            seen, seen_sites, changes = len(self.trace), len(self._sites), self._scene_changes
            # The memory the next step is decided with, for its line of the step log.
            self.memory_before_step = memory_to_json(memory, sites=self._sites, site_keys=self._site_keys,
                                                     scene_changes=self._scene_changes,
                                                     moved=self._moved, idle=idle)
            if idle >= MAX_IDLE_DECISIONS:
                # Every decision since the last step passed an object over without trying
                # anything: nothing will change the scene, so stop rather than go round for ever.
                self.stop_reason = "gave up: the decisions went round the objects left without acting"
                return
            if env.holding:
                held = self._handle_held(env, held, memory)
            else:
                obs = env.observe()
                nxt = next_object(obs, goal_obs, self.grid, self.segmenter, self.graph_kind, self.similarity,
                                  goal_cache, remembered=memory.whereabouts, object_value=self._object_value(obs))
                self._nxt = nxt
                for s in nxt.current_segments:
                    if nxt.goal_of.get(s.index) is not None:
                        memory.whereabouts[nxt.goal_of[s.index]] = point_on(s.mask)
                if nxt.chosen is None:
                    self.stop_reason = _nothing_left(nxt)
                    return
                held = self._act(env, obs, nxt, memory)
                if held == ALL_SETTLED:
                    self.stop_reason = ("done: every goal object matched at or near its goal (those off it by more "
                                        f"than {AT_GOAL_TOLERANCE * 100:.0f} cm placed there {MAX_GOAL_PLACEMENTS} "
                                        "times already), nothing else on the table")
                    return
                if held is False:
                    self.stop_reason = ("gave up: every object left has had its share of attempts or waits for a "
                                        "goal spot that nothing can clear; left: " + ", ".join(self.left_alone))
                    return
            idle = 0 if len(self.trace) > seen else idle + 1
            if self._scene_changes > changes:
                memory.deferred.clear()  # the scene changed: a blocked goal spot may be free now
                memory.could_not_make_room.clear()  # and a neighbour may have somewhere to go
                memory.grasp_blocked.clear()  # and a blocked grasp may be clear
                for key, history in memory.histories.items():
                    history.failed_pushes.clear()  # and a push that could not be planned may be
                    # So may a grasp, where the change was near enough to have moved the
                    # neighbours in its way (a flat screwdriver's grasps all failed to plan among
                    # its neighbours; when they had gone, only pushes were tried, all refused,
                    # and it was left on the table). Not everywhere: each retry of a blocked
                    # object costs failed plans, and the episode caps those.
                    if history.last_xy is None or any(np.hypot(history.last_xy[0] - x, history.last_xy[1] - y)
                                                      < REPLAN_RADIUS for x, y in self._sites[seen_sites:]):
                        history.plan_failures = 0
                        # Attempts that moved nothing do not use up its share: a large marker
                        # and a foam brick spent theirs on grasps and pushes the hand could not
                        # plan among their neighbours, and were still on the table when the
                        # neighbours had gone and the agent gave up (16-20 objects, selective 1).
                        if key in memory.attempts:
                            memory.attempts[key] = min(memory.attempts[key], self._moved.get(key, 0))
                self._crowded_out_back(memory, self._sites[seen_sites:], self._site_keys[seen_sites:])
            yield from self.trace[seen:]

    def _object_value(self, obs):
        """For the no-sequencing baseline ("unsequenced"): the action selector's value of its best
        action on an object in this observation (None for the graphs, which do not use it)."""
        if self.graph_kind != UNSEQUENCED:
            return None
        net_hm = self._net_heightmap(obs)
        return lambda hm, seg: self.actions.object_value(hm, net_hm, seg)

    def _net_heightmap(self, obs):
        """The 4 mm heightmap of `obs`, made once per observation: the ranking without
        sequencing and the decision on the chosen object read the same one, and the Q-map
        selector caches its maps by it (`QMapActions.maps`)."""
        if self._net_hm is None or self._net_hm[0] is not obs:
            self._net_hm = (obs, make_heightmap(obs, self.net_grid))
        return self._net_hm[1]

    def _execute(self, env, action: Action, decision: dict, place: PlaceDecision | None = None, qmaps=None):
        """Execute through the Env and keep the step's full account (maps included) in the trace."""
        record = env.execute(action, decision)
        self.trace.append(StepTrace(record, self._nxt, place, qmaps))
        if record.executed and action.kind in ("GRASP", "PUSH"):
            key = decision.get("object_key")
            self._moved[key] = self._moved.get(key, 0) + 1
        changed = _changed_the_scene(action, record)
        self._scene_changes += changed
        if changed and action.kind in ("GRASP", "PLACE", "PUSH"):
            self._sites.append((action.x, action.y))
            self._site_keys.append(decision.get("object_key"))
            if action.kind == "PUSH":
                self._sites.append((action.x + self.scenario.motion.push_length * np.cos(action.theta),
                                    action.y + self.scenario.motion.push_length * np.sin(action.theta)))
                self._site_keys.append(decision.get("object_key"))
        return record

    # -- one decision -----------------------------------------------------------------------
    def _act(self, env, obs, nxt, memory):
        # (Every segment's key: a neighbour moved aside to make room may be a goal object at its goal.)
        segments, keys = self._keyed_segments(nxt, memory)
        order = [nxt.chosen] + sorted((i for i in nxt.scores if i != nxt.chosen), key=lambda i: -nxt.scores[i])
        # An object that stepped aside for other goal objects' spots waits until they are home,
        # and a tall one whose goal stands beside a lower one's waits until that one is home.
        waiting = {i for i in order if self._waits_for(keys[i], nxt, memory) or self._tall_waits(i, nxt, memory)
                   or self._crowded_waits(keys[i], memory)}
        order = [i for i in order if i not in waiting] + [i for i in order if i in waiting]
        for i in order:
            memory.history(keys[i]).last_xy = segments[i].world_xy
        eligible = [i for i in order
                    if memory.attempts.get(keys[i], 0) < MAX_ATTEMPTS_PER_OBJECT and keys[i] not in memory.deferred]
        settled = {i for i in order if self._settled(keys[i], segments[i], nxt, memory)}
        eligible = [i for i in eligible if i not in settled]
        if not eligible:
            if settled and all(i in settled for i in order):
                return ALL_SETTLED
            # What each object left was given up for, so that a lost episode's record says it.
            self.left_alone = [f"{keys[i]} ({_why_left_alone(keys[i], memory)})" for i in order if i not in settled]
            return False
        fresh = [i for i in eligible if keys[i] not in memory.grasp_blocked]
        passing_over = bool(fresh) and len(memory.grasp_blocked) < MAX_GRASP_BLOCKED
        index = fresh[0] if passing_over else eligible[0]
        # The object a neighbour was just moved aside for has its turn before the sequencer's
        # order goes on: a buffered Rubik's cube, boxed in by a sugar box standing at its goal,
        # had the box moved aside for it, but the next object in order was taken, then the box
        # put back, and the cube's grasps were refused again until the agent gave up on it
        # (Table 3, 20 objects, no graph, episode 1 at 534ed6c).
        room_made = {other for other, moved in memory.aside_for.values() if self._moved.get(other, 0) == moved}
        index = next((i for i in eligible if keys[i] in room_made), index)
        key = keys[index]
        # A neighbour asked to make room for a boxed-in object goes first, to a buffer spot.
        room_for = room_xy = room_why = None
        for i in segments:
            if keys[i] in memory.make_room and memory.attempts.get(keys[i], 0) < MAX_ATTEMPTS_PER_OBJECT:
                index, key, (room_for, room_xy, room_why) = i, keys[i], memory.make_room[keys[i]]
                break
        memory.make_room.clear()  # a request for a neighbour not seen now lapses

        def give_way(k) -> bool:
            """Pass over an object whose grasps all failed to plan, if another can have its turn."""
            if not passing_over or k in memory.grasp_blocked or not any(keys[i] != k for i in fresh):
                return False
            memory.grasp_blocked.add(k)
            memory.attempts[k] -= 1  # nothing was done to it
            return True

        def no_grasp_left() -> bool:
            """The selector has no grasp of the object left to offer in this image, every one it
            offered having failed to plan: another object has its turn if one can, else the
            neighbour in the way is asked to make room (after MAKE_ROOM_AFTER_ROUNDS such
            decisions). True: this decision ends here. Without the second, a Rubik's cube
            boxed in by goal objects at their goals, its grasps all refused and every push
            starting on a neighbour, was left on the table (16-20 selective episode 13 at
            db84833). A decision in which it gave way counts towards asking, as one whose
            proposals outlast the plans a decision may try: a plum whose eight grasps all met a
            foam brick and a pudding box gave way in each of its decisions, some other object
            moving in between, and room was never asked for it (Table 3, 20 objects, position
            graph, episode 7 at 1baf4ae)."""
            if room_for is None and self._ask_for_room(key, seg, segments, keys, memory,
                                                       memory.history(key).in_the_way):
                return True
            return give_way(key)

        seg = segments[index]
        base = {"policy": "agent", "chosen_segment": int(index), "sequenced": int(nxt.chosen),
                "object_key": key, "goal_of": None if nxt.goal_of.get(index) is None else int(nxt.goal_of[index]),
                "similarity_scores": {int(k): float(v) for k, v in nxt.scores.items()},
                "segments": len(nxt.current_segments), "goal_segments": len(nxt.goal_segments),
                "at_goal": sorted(int(i) for i in nxt.at_goal), "timings": nxt.timings,
                "tracked": sorted(int(i) for i in nxt.tracked)}
        if waiting:
            base["waiting"] = sorted(int(i) for i in waiting)
        if room_for is not None:
            base = {**base, "room_for": room_for, "why": MAKE_ROOM_WHY[room_why]}
        net_hm = self._net_heightmap(obs)
        keep_out = _push_keep_out(nxt)
        memory.attempts[key] = memory.attempts.get(key, 0) + 1
        force = _grasp_only(seg, nxt)
        action, why = self.actions.decide(nxt.heightmap, net_hm, seg, memory.history(key), force=force,
                                          protected=keep_out)
        if action is None:
            # Its grasps used up in earlier looks, all refused, or a push of it refused, and no
            # push to offer: the neighbour in the way is asked to make room, as when the
            # proposals run out within a decision. Without this, a screwdriver beside a standing
            # mustard bottle spent its remaining attempts on "nothing to push" and was given up
            # (Table 3, 20 objects, accessibility graph, episode 0, replayed at ef4aa37), and so
            # did a pudding box with no grasp whose push started on a neighbour (graph none,
            # episode 1 at 1baf4ae). Nothing offered from the first look on is no different: a
            # large marker lying against a bowl at its goal (every grasp would close on the bowl
            # too, no push offered) spent its six attempts in six decisions, no step logged, and
            # was given up (graph none and accessibility, episode 5 at 1baf4ae).
            if room_for is None:
                no_grasp_left()
            self._room_not_made(room_for, key, memory)
            return None
        if action.kind == "PUSH" and room_for is not None:
            memory.attempts[key] -= 1  # a push could shove it into the object it makes room for
            self._room_not_made(room_for, key, memory)
            return None
        if action.kind == "PUSH":
            # A push because its grasps failed to plan in an earlier look: the next object first.
            if memory.history(key).plan_failures and no_grasp_left():
                return None
            return self._push(env, action, why, base, memory, key, (nxt.heightmap, net_hm, seg), keep_out)
        goal_segments = {g.index: g for g in nxt.goal_segments}

        def place_for(i, s, g, aside=True):
            goal = nxt.goal_of.get(i)
            place = self._place_decision(net_hm, s, g, goal_segments.get(goal), goal is not None)
            if aside and room_for is not None and i == index and place.kind != "BIN" and not (
                    room_why == RESTS_ON_IT and place.kind == "PLACE"
                    and np.hypot(place.x - room_xy[0], place.y - room_xy[1]) >= MAKE_ROOM_CLEAR):
                # Aside, even from its goal. Taken off an object it rested on, it may go to its
                # goal if that is well away. (A neighbour in the hand's way always goes aside:
                # sent to its goal instead, one 11 cm from another goal object's spot near the
                # robot left no placement there that could be planned; Table 3, 10 objects, no
                # graph, episode 0 at 645f86e.)
                return replace(place, kind="BUFFER")
            occupant = None  # (found once: the footprint's search is a distance transform)
            partly_on_something = place.kind == "PLACE" and goal is not None and \
                place.occupied_fraction > PLACED_OVER_FRACTION
            if partly_on_something and memory.goal_overlap.get(keys[i], 0.0) > PLACED_OVER_FRACTION:
                # Placed on something here before, and taken up again (PLACED_OVER_FRACTION).
                place = replace(place, kind="BUFFER", placed_over_before=True)
            elif partly_on_something and keys[i] in memory.crowded_out:
                # Set aside before, every placement here refused for a neighbour it would come down
                # on or against: the segment that covers part of the spot is the occupant, cleared
                # first (unless it is at its own goal, below). A rim-held bowl with 14 % of its
                # footprint on an orange was refused at its goal 40 times and put back each time,
                # the orange never cleared (Table 3, 20 objects, no sequencing, episode 4 at 835c076).
                occupant = self._occupant(place, segments, s, g)
                if occupant is not None:
                    place = replace(place, kind="BUFFER", crowded_before=True)
            if place.kind == "BUFFER" and goal_segments.get(goal) is not None and \
                    (occupant if occupant is not None else self._occupant(place, segments, s, g)) in nxt.at_goal:
                # What covers the matched spot is a goal object at its own goal: the goal image
                # puts the two side by side and the placer's footprint met the neighbour's edge.
                # Cleared as an occupant, it is only put back where it was: one was picked up
                # and placed at its goal four times in a row, then pushed off it, and the
                # episode was lost (Table 3, 20 objects, position graph, episode 0, replayed at
                # 3930526). Placed at its goal instead; where there is no room the planner
                # refuses, and the object is set aside and room asked for, as at any crowded goal.
                place = replace(place, kind="PLACE", beside_home_object=True)
            return _agree_with_goal(place, s, g, goal_segments.get(goal))

        grasp, seg_index = action, index
        place = place_for(index, seg, grasp)
        occupant = self._occupant(place, segments, seg, grasp) if place.kind == "BUFFER" and room_for is None else None
        okey = None if occupant is None else keys[occupant]
        keep_off = None  # cells a buffer spot keeps clear of (the goal spot an occupant is cleared from)
        if place.kind == "BUFFER":
            base = {**base, "occupant": None if occupant is None else int(occupant), "occupant_key": okey}
        occupant_waits = okey is not None and (okey in memory.deferred or self._crowded_waits(okey, memory))
        if place.kind == "BUFFER" and room_for is None and key in memory.buffered and (
                okey is None or memory.attempts.get(okey, 0) >= MAX_ATTEMPTS_PER_OBJECT or occupant_waits):
            # Already in a buffer, and its goal spot is held by something grasps could not move
            # (or by nothing the segmentation sees): push the occupant off the spot, a couple
            # of times at most, else leave this object where it is until the scene changes. An
            # occupant that itself waits for its own goal spot is left alone, and so is this
            # object: picked up again, it went back to the same buffer spot three times in a
            # row (3-7 objects, swap episode 2). So is one that waits for a change at its own
            # crowded goal (`_crowded_waits`): five times running, until the buffered object's
            # attempts were spent (Table 3, 20 objects, no sequencing, episode 9 at 835c076).
            memory.attempts[key] -= 1
            if okey is not None and not occupant_waits and memory.history(okey).pushes < MAX_OCCUPANT_PUSHES:
                push, why = self.actions.decide(nxt.heightmap, net_hm, segments[occupant], memory.history(okey),
                                                force="PUSH", protected=keep_out)
                if push is not None:
                    base = {**base, "chosen_segment": int(occupant), "object_key": okey, "redirected_from": int(index),
                            "why": "push the occupant that grasps could not move off a buffered object's goal spot"}
                    return self._push(env, push, why, base, memory, okey,
                                      (nxt.heightmap, net_hm, segments[occupant]), keep_out)
            memory.deferred.add(key)
            return None
        if occupant is not None and okey not in memory.deferred and not self._crowded_waits(okey, memory):
            # (A deferred occupant waits for its own goal spot: redirecting to it again would
            # only defer it again, and the agent went round that for ever in a swap episode.
            # Nor is one just set aside or put back from its crowded goal, until the scene
            # changes there (`_crowded_waits`): a bowl on a cube's goal spot was taken up to
            # clear it, refused at its own goal eight times and put back, twice running; Table
            # 3, 20 objects, position graph, episode 15 at 1baf4ae, rebuilt at 6c77e6f.)
            if memory.attempts.get(okey, 0) < MAX_ATTEMPTS_PER_OBJECT:
                memory.attempts[key] -= 1  # not spent on this object after all
                memory.attempts[okey] = memory.attempts.get(okey, 0) + 1
                oseg = segments[occupant]
                base = {**base, "chosen_segment": int(occupant), "object_key": okey,
                        "redirected_from": int(index), "why": "clear the goal spot of the sequenced object first"}
                force = _grasp_only(oseg, nxt)
                action, why = self.actions.decide(nxt.heightmap, net_hm, oseg, memory.history(okey), force=force,
                                                  protected=keep_out)
                if action is None:
                    return None
                if action.kind == "PUSH":
                    return self._push(env, action, why, base, memory, okey, (nxt.heightmap, net_hm, oseg), keep_out)
                grasp, seg, key, seg_index = action, oseg, okey, occupant
                place = place_for(occupant, seg, grasp)
                # Set aside, it must not go back onto the spot it is cleared from (a buffer
                # spot may cover goal spots when no other is free).
                spot = goal_segments.get(nxt.goal_of.get(index))
                keep_off = None if spot is None else spot.mask
        history = memory.history(key)
        goal = _goal_index(key)
        goal_spots = self._other_goal_spots(goal, nxt)
        # Moved aside for room, an object goes MAKE_ROOM_CLEAR from the spot it makes room at and
        # OTHER_SPOT_APART from where it was picked up (the TCP's discs): named by another's
        # refused grasps (the hand's far end would meet it), a goal object already 15 cm from
        # that one was set down 0.3 cm from where it was picked up, and no room was made (Table
        # 3, 20 objects, unsequenced, episode 9 rebuilt at dda92ad).
        avoid = () if room_xy is None else ((*room_xy, MAKE_ROOM_CLEAR), (grasp.x, grasp.y, OTHER_SPOT_APART))
        avoid += tuple((x, y, OTHER_SPOT_APART) for x, y in memory.refused_spots.get(key, ()))
        for _ in range(MAX_PLANS_PER_DECISION):
            plan = self._held_plan(place, grasp, net_hm, seg, goal_spots=goal_spots,
                                   may_intrude=key in memory.yielded, avoid=avoid, keep_off=keep_off)
            if plan[0][0] == "RETURN" and room_for is not None:  # (never redirected to an occupant)
                # Asked to make room and no buffer spot is free: a goal object goes to its own
                # goal instead, if that is free and well away from the spot it makes room at.
                # 15 of the 64 requests in the Table 3 20-object records at 1baf4ae led to no
                # step; rebuilt there, 13 neighbours had no buffer spot, and 2 of them a free
                # goal (the other 11: `_room_not_made`).
                home_place = place_for(index, seg, grasp, aside=False)
                if home_place.kind == "PLACE" and np.hypot(home_place.x - room_xy[0],
                                                           home_place.y - room_xy[1]) >= MAKE_ROOM_CLEAR and np.hypot(
                        home_place.x - grasp.x, home_place.y - grasp.y) >= OTHER_SPOT_APART:
                    place = home_place
                    plan = self._held_plan(place, grasp, net_hm, seg, goal_spots=goal_spots,
                                           may_intrude=key in memory.yielded, avoid=avoid, keep_off=keep_off)
            if plan[0][0] == "RETURN":
                # Its goal spot is taken and no buffer spot is free: picking it up would only
                # put it back. It waits until some action changes the scene.
                memory.attempts[key] -= 1
                memory.deferred.add(key)
                self._room_not_made(room_for, key, memory)
                return None
            if room_for is None and self._risky_refinement(grasp, seg, key, nxt, memory):
                # (Not one asked to make room: settling it would drop the request.)
                memory.attempts[key] -= 1
                memory.goal_placements[key] = MAX_GOAL_PLACEMENTS  # settled: left where it is
                return None
            then = plan[0][1]
            decision = {**base, "action": "GRASP", **_loggable(why), "place": place.summary()}
            record = self._execute(env, Action("GRASP", grasp.x, grasp.y, grasp.z, grasp.theta, then,
                                               disturb=key in memory.may_disturb), decision, place, why.get("qchoice"))
            if record.success:
                break
            if not record.executed and record.decision.get("rests_on_it"):
                if self._take_off_first(record, segments, seg_index, keys, key, seg, memory):
                    return None
                continue  # lifted anyway
            if record.executed:
                history.grasp_failures += 1
                history.pushes_since_grasp = 0
            else:
                history.plan_failures += 1
                named = [tuple(p) for p in record.decision.get("in_the_way", ())]
                if named:  # this decision's, nearest first, before the last decision's
                    history.in_the_way = named + [p for p in history.in_the_way if p not in named]
            history.failed_grasps.append((grasp.x, grasp.y, why.get("q", {}).get("rotation")))
            if record.executed or env.budget_left <= 0:
                return None  # the hand went down and came back empty: look again
            # Planning failed before anything moved: the selector's next proposal, same image.
            action, why = self.actions.decide(nxt.heightmap, net_hm, seg, history, force=force, protected=keep_out)
            if action is None:
                no_grasp_left()
                return None
            if action.kind == "PUSH":
                if no_grasp_left():
                    return None
                return self._push(env, action, why, base, memory, key, (nxt.heightmap, net_hm, seg), keep_out)
            grasp = action
            place = place_for(seg_index, seg, grasp)
        else:
            if room_for is None and self._ask_for_room(key, seg, segments, keys, memory, history.in_the_way):
                return None
            give_way(key)
            return None
        history.grasp_failures = history.plan_failures = history.pushes_since_grasp = 0
        history.in_the_way.clear()
        memory.whereabouts.pop(goal, None)  # in the hand now, not where it was
        grasp_yaw = float(record.decision.get("grasp_yaw", grasp.theta))
        actions = [self._concrete(kind, then, grasp, grasp_yaw) for kind, then in plan]
        yields_to = frozenset(int(g) for g in getattr(plan, "yields_to", ()))
        decision = {**base, "place": place.summary(), **({"yields_to": sorted(yields_to)} if yields_to else {})}
        return HeldPlan(actions, decision, key, place, yields_to, room_for)

    def _keyed_segments(self, nxt, memory: AgentMemory) -> tuple[dict, dict]:
        """The look's segments by index, and each one's object key (`_key`; an object not in
        the goal keeps the key of the one it was last seen as, `_track_keys`)."""
        segments = {s.index: s for s in nxt.current_segments}
        if self._keys_of is not nxt:
            keys = {i: self._key(s, nxt.goal_of.get(i)) for i, s in segments.items()}
            keys.update(self._track_keys([i for i in segments if nxt.goal_of.get(i) is None], segments, keys, memory))
            self._keys_of, self._keys_cache = nxt, keys
        return segments, self._keys_cache

    @staticmethod
    def _track_keys(loose, segments, keys, memory: AgentMemory) -> dict:
        """Keys for the segments `loose` (objects not in the goal) that follow each object
        across looks: a segment takes the key of the object last seen (`AgentMemory.looks`)
        nearest to it and like it, within TRACK_RADIUS; one with none near takes its look's
        key (`_key`), numbered where another object has that key. By look alone, a plum's key
        changed when its mean colour crossed a step of the coarse code, and what the agent had
        tried on it was forgotten; a lemon and a banana shared one key, and each had the
        other's attempts (Table 3, 20 objects at 1baf4ae: 12 of 232 objects had two keys,
        and 11 keys were shared, counted by the nearest object to each action)."""
        pairs = []
        for i in loose:
            (x, y), rgb, h = segments[i].world_xy, np.asarray(segments[i].mean_color), float(segments[i].max_height)
            for k, (kx, ky, *seen) in memory.looks.items():
                near = float(np.hypot(x - kx, y - ky))
                colour = float(np.linalg.norm(np.subtract(seen[:3], rgb)))
                height = abs(seen[3] - h)
                if near <= TRACK_RADIUS and colour <= TRACK_COLOUR and height <= TRACK_HEIGHT:
                    pairs.append((near / TRACK_RADIUS + colour / TRACK_COLOUR + height / TRACK_HEIGHT, i, k))
        tracked, taken = {}, set()
        for _, i, k in sorted(pairs):  # the closest pairs first, each segment and key once
            if i not in tracked and k not in taken:
                tracked[i] = k
                taken.add(k)
        for i in loose:
            if i not in tracked:
                key, n = keys[i], 1
                while key in memory.looks or key in taken:
                    n += 1
                    key = f"{keys[i]}#{n}"
                tracked[i] = key
                taken.add(key)
        for i, k in tracked.items():
            s = segments[i]
            memory.looks[k] = (*s.world_xy, *(float(c) for c in s.mean_color), float(s.max_height))
        return tracked

    def _take_off_first(self, record, segments, own, keys, key, seg, memory) -> bool:
        """A grasp or push of `key` (segment `own`) refused because something rests on what it
        would move: that goes first (True: this decision ends); if it was asked to
        MAX_LIFT_OFF_ASKS times already, or the image shows nothing there to take, `key` may
        now be moved anyway (False). It goes aside, as a neighbour in the hand's way does: its
        goal may be where it is, on this object (a pudding box propped on a screwdriver's end
        was taken off and placed at its goal, back on the screwdriver)."""
        first = self._resting_on_it(record.decision["rests_on_it"], segments, own, keys, key, memory)
        if first is None:
            memory.may_disturb.add(key)
            return False
        asked = (key, keys[first])
        memory.lift_off_asks[asked] = memory.lift_off_asks.get(asked, 0) + 1
        self._make_room(keys[first], key, seg.world_xy, memory, RESTS_ON_IT)
        memory.attempts[key] -= 1  # nothing was done to it
        return True

    def _push(self, env, push, why, base, memory, key, seen, protected=None):
        """Push; a push whose plan fails before anything moves gives way to the selector's
        next push on the same image (`seen`: the heightmaps and the segment it decided on;
        `protected`: the cells of the objects at their goal, which pushes keep out of). One
        refused because something rests on what it would move asks for that to go first."""
        history = memory.history(key)
        for _ in range(MAX_PLANS_PER_DECISION):
            action = Action("PUSH", push.x, push.y, 0.0, push.theta, disturb=key in memory.may_disturb)
            record = self._execute(env, action, {**base, "action": "PUSH", **_loggable(why)}, None, why.get("qchoice"))
            if not record.executed and record.decision.get("rests_on_it"):
                segments, keys = self._keyed_segments(self._nxt, memory)
                if self._take_off_first(record, segments, seen[2].index, keys, key, seen[2], memory):
                    return None
                continue  # pushed anyway
            if record.executed and not record.success:
                # It changed nothing (its success signal), so the next look sees the scene it
                # saw and would choose it again: a Q-map push on a box at the table's edge was
                # made five times over, with the same three refused before each (full-arm
                # benchmark, 10 objects, episode 0 with the shipped weights at 534ed6c).
                history.failed_pushes.append((push.x, push.y, push.theta))
            if record.executed or env.budget_left <= 0:
                history.pushes += record.executed
                history.pushes_since_grasp += record.executed
                break
            history.failed_pushes.append((push.x, push.y, push.theta))
            push, why = self.actions.decide(*seen, history, force="PUSH", protected=protected)
            if push is None or (push.x, push.y, push.theta) in history.failed_pushes:
                break  # no other push to offer
        if record.success:
            history.grasp_failures = history.plan_failures = 0  # it moved: grasps get a fresh chance
            history.failed_grasps.clear()
            history.in_the_way.clear()
            goal = _goal_index(key)
            if goal is not None and goal in memory.whereabouts:
                memory.whereabouts[goal] = self._pushed_cell(memory.whereabouts[goal], push, seen[2].mask)
        return None

    def _pushed_cell(self, cell, push, mask) -> tuple[int, int]:
        """Where the remembered `cell` on a pushed goal object has gone: as far along the push
        as the fingers went beyond the object's near side (its mask's nearest cell in the
        fingers' lane). A box near the robot's base, kept as its goal object only by where it
        had been, was pushed 10 cm, seen as an object not in the goal, pushed back as one to
        clear away, and so on (Table 3, 20 objects, position graph, episode 0 at 534ed6c)."""
        d = np.array([np.cos(push.theta), np.sin(push.theta)])
        xs, ys = self.grid.to_world(*np.nonzero(mask))
        ahead = (xs - push.x) * d[0] + (ys - push.y) * d[1]
        # The closed jaw's lane: what of the object lies in it meets the fingers first.
        lane = np.abs(-(xs - push.x) * d[1] + (ys - push.y) * d[0]) <= CLOSED_JAW_HALF_WIDTH
        near = float(ahead[lane].min() if lane.any() else ahead.min()) if len(ahead) else 0.0
        moved = float(np.clip(self.scenario.motion.push_length - max(near, 0.0), 0.0, None))
        x, y = self.grid.to_world(*cell)
        return tuple(int(v) for v in self.grid.to_cell(float(x) + moved * d[0], float(y) + moved * d[1]))

    def _handle_held(self, env, held: HeldPlan | None, memory: AgentMemory):
        """Execute the next action of the held object's plan; RELEASE when nothing is left."""
        if held is None or not held.actions:
            self._execute(env, Action("RELEASE"), {"policy": "agent", "why": "no placement left for the held object"})
            return None
        action, why, kind = held.actions.pop(0)
        record = self._execute(env, action, {**held.decision, "action": action.kind, "why": why}, held.place)
        if kind in ("PLACE", "PLACE_TURNED") and not record.executed and \
                "neighbour is in the way" in getattr(record, "reason", ""):
            held.crowded = True
        if kind in ("BUFFER", "SET_DOWN") and not record.executed:
            memory.refused_spots.setdefault(held.object_key, []).append((float(action.x), float(action.y)))
        if record.success:
            (memory.buffered.add if kind == "BUFFER" else memory.buffered.discard)(held.object_key)
            if action.kind == "PLACE" and held.object_key in memory.looks:  # set down elsewhere: seen there next
                memory.looks[held.object_key] = (float(action.x), float(action.y), *memory.looks[held.object_key][2:])
            if kind in SET_ASIDE_KINDS and held.yields_to:
                memory.yielded[held.object_key] = set(held.yields_to)
            if kind in ("PLACE", "PLACE_TURNED"):
                memory.goal_placements[held.object_key] = memory.goal_placements.get(held.object_key, 0) + 1
                if held.place is not None:
                    memory.goal_overlap[held.object_key] = held.place.occupied_fraction
            if kind in SET_ASIDE_KINDS + ("PLACE", "PLACE_TURNED") and held.room_for is not None:
                # (Home, when no buffer spot was free: the object it made room for goes next.)
                memory.aside_for[held.object_key] = (held.room_for, self._moved.get(held.room_for, 0))
            if kind in SET_ASIDE_KINDS and held.crowded:
                if held.room_for is None:
                    self._ask_for_room_at_goal(held, memory)
                if held.place is not None:
                    spent, _, returned = memory.crowded_out.get(held.object_key, (0, None, 0))
                    memory.crowded_out[held.object_key] = (spent + 1, (float(held.place.x), float(held.place.y)),
                                                           returned)
                    memory.crowded_waits.add(held.object_key)
            goal = _goal_index(held.object_key)
            if goal is not None and action.kind == "PLACE":  # the grasp point, now on the table
                memory.whereabouts[goal] = tuple(int(v) for v in self.grid.to_cell(action.x, action.y))
        return held

    # -- placement ----------------------------------------------------------------------------
    def _place_decision(self, net_hm, seg, grasp, goal_segment=None, in_goal: bool = True) -> PlaceDecision:
        """The placer's decision for `seg` grasped at `grasp`. With target classification by
        matching, `goal_segment` (the matched goal object) bounds the search, and an object
        the matching left out of the goal (`in_goal` False) goes to the bin."""
        mask = downsample_mask(seg.mask, 2, self.net_grid.shape)
        row, col = self.net_grid.to_cell(grasp.x, grasp.y)
        channels = heightmap_channels(net_hm.color, net_hm.height)
        stack = np.concatenate([channels, mask[None].astype(np.float32)], axis=0)
        crop = crop_around(stack, int(row), int(col), CROP_STORE)
        footprint = crop_around(mask[None].astype(np.float32), int(row), int(col), FOOTPRINT_STORE)[0]
        occupied = self._taken_cells(net_hm, seg, _dilate(mask, 2))
        if not self.classify_by_matching:
            return self.placer.decide(crop, self._goal_input, occupied, self.net_grid, footprint=footprint)
        if not in_goal or goal_segment is None:
            decision = self.placer.decide(crop, self._goal_input, occupied, self.net_grid, footprint=footprint)
            decision.kind = "BIN"  # the goal matching found no goal object for it
            return decision
        region = _dilate(downsample_mask(goal_segment.mask, 2, self.net_grid.shape), 4)
        return self.placer.decide(crop, self._goal_input, occupied, self.net_grid, goal_region=region,
                                  footprint=footprint)

    def _taken_cells(self, net_hm, seg, own) -> np.ndarray:
        """Cells (of the 4 mm grid) that something other than `seg` stands on now: higher than
        the table, or inside another object's segment. The floor of a bowl is barely above the
        table, and by height alone a pear's goal inside a bowl looked free: the pear was set
        down in the bowl, and with it standing there no rim grasp of the bowl could be planned
        (Table 3, 20 objects, position graph, episode 3). `own`: `seg`'s cells, left out."""
        taken = net_hm.height > MIN_HEIGHT
        for index, cells in self._segment_cells().items():
            if index != seg.index:
                taken = taken | cells
        return taken & ~own

    def _segment_cells(self) -> dict:
        """The latest look's segments on the 4 mm grid (index -> cells), computed once a look:
        a decision asks `_taken_cells` for every placement and buffer spot it weighs."""
        if self._nxt is None:
            return {}
        if self._segment_cells_of is not self._nxt:
            self._segment_cells_of = self._nxt
            self._segment_cells_cache = {s.index: downsample_mask(s.mask, 2, self.net_grid.shape)
                                         for s in self._nxt.current_segments}
        return self._segment_cells_cache

    def _occupant(self, place: PlaceDecision, segments: dict, held_seg, grasp) -> int | None:
        """The segment covering most of the held object's footprint placed at the matched goal
        spot, or within OCCUPANT_MARGIN of it (other than the object itself): what must go
        before the object can. (Looked for in an 8 cm square about the TCP's place, the orange
        on a rim-held bowl's goal spot, 14 cm from the rim, was not found; Table 3, 20 objects,
        no sequencing, episode 4 at 835c076.)"""
        from scipy.ndimage import distance_transform_edt

        footprint = np.zeros(self.grid.shape, bool)
        footprint[self._placed_cells(held_seg, grasp, place.x, place.y, place.rotation)] = True
        # With a margin: the placer's 8 mm footprint meets a neighbour's edge that the outline misses.
        near = distance_transform_edt(~footprint) * self.grid.resolution <= OCCUPANT_MARGIN
        best, best_overlap = None, 0
        for i, s in segments.items():
            if s is held_seg:
                continue
            overlap = int(s.mask[near].sum())
            if overlap > best_overlap:
                best, best_overlap = i, overlap
        return best

    def _held_plan(self, place: PlaceDecision, grasp, net_hm, seg, goal_spots=None, may_intrude=True,
                   avoid=(), keep_off=None) -> list:
        """(kind, then) pairs for the held object, best first; `then` as GRASP's argument
        (the hand yaw at release for the proposal's yaw). `goal_spots`: goal index -> the
        other goal objects' spots (`_other_goal_spots`); a turned placement that would take
        one comes after setting the object aside unless `may_intrude`, and the plan's
        `yields_to` names the spots so left free. `avoid`: (x, y, radius) discs a buffer spot keeps
        out of; `keep_off`: heightmap cells (a goal spot) the object set aside keeps clear of."""
        turn = place.rotation
        plan = _Plan()
        intruding = []
        if place.kind == "PLACE":
            plan.append(("PLACE", ("place", place.x, place.y, grasp.theta + turn)))
            # The hand may not fit down at that yaw (a tall neighbour in the way of its body,
            # a joint limit); the same spot turned a little is still "at the goal" (the
            # paper's completion is by position) and beats taking the object back. It turns
            # about the object's centre, which stays where the placement puts it: turned about
            # the grasp point, a gelatin box held 3-4 cm off its centre and turned by 45
            # degrees landed 5.4 cm from its goal (16-20 selective episode 4 at dc228ca).
            # The pivot is the middle of the object's outline, not the centroid of what is seen
            # of it: a screwdriver's handle weighs the centroid 3.4 cm towards it, and turned by
            # 45 degrees about the centroid it was left 5.1 cm from its goal (Table 3, 10
            # objects, episode 0); end for end, twice that. The outline's middle is where a
            # flip leaves the footprint, and where an object's frame usually sits.
            pivot = outline_centre(seg, self.grid)
            centre = np.array([place.x, place.y]) + _turned_offset(seg, grasp, turn, about=pivot)
            at_goal_yaw = self._spots_taken(seg, grasp, place.x, place.y, turn, goal_spots)
            for d in PLACE_TURNS_DEG:
                yaw = turn + np.radians(d)
                x, y = centre - _turned_offset(seg, grasp, yaw, about=pivot)
                option = ("PLACE_TURNED", ("place", float(x), float(y), grasp.theta + yaw))
                taken = {g for g, area in self._spots_taken(seg, grasp, x, y, yaw, goal_spots).items()
                         if area >= at_goal_yaw.get(g, 0.0) + GOAL_SPOT_INTRUSION}
                if taken and not may_intrude:
                    intruding.append(option)
                    plan.yields_to |= taken
                else:
                    plan.append(option)
        # Where it goes when that cannot be planned: free table space (a buffer spot), else
        # back where it was picked up (that spot is free now), unturned.
        aside, elsewhere = [], []
        if place.kind in ("PLACE", "BUFFER", "BIN"):
            spot_turn = 0.0 if place.kind == "BIN" else turn
            spot = self._buffer_spot(net_hm, seg, grasp, avoid=avoid, turn=spot_turn, keep_off=keep_off)
            # No spot for its outline as it would lie: one for it turned a quarter or end for end.
            # Without one, a banana whose goal and every turn were refused, and its pick-up spot
            # too, went to the bin (Table 3, 20 objects, position graph, episode 6 at 1baf4ae).
            no_spot = set()  # turns found with no spot: none with more discs to avoid either
            for extra in OTHER_SPOT_TURNS if spot is None and place.kind != "BIN" else ():
                spot = self._buffer_spot(net_hm, seg, grasp, avoid=avoid, turn=turn + extra, keep_off=keep_off)
                if spot is not None:
                    spot_turn = turn + extra
                    break
                no_spot.add(extra)
            if spot is not None:
                aside.append(("SET_DOWN", ("place", spot[0], spot[1], grasp.theta)) if place.kind == "BIN"
                             else ("BUFFER", ("place", spot[0], spot[1], grasp.theta + spot_turn)))
            if place.kind != "BIN" and spot is not None and _turned(spot_turn):
                # Set aside turned (as it lies at its goal), the hand's yaw may be beyond what
                # the arm can reach there. As it lies now, the hand keeps the yaw it picked the
                # object up with; turned the other way round, the wrist turns the other way. A
                # flat screwdriver was carried to a buffer spot at its goal's turn four times
                # ("place pose beyond the joint limits"), put back each time, and the fifth
                # time, put back refused too, went to the bin (Table 3, 20 objects, no graph,
                # episode 8 at 1baf4ae).
                tried = [spot_turn, *([] if spot_turn == turn else [turn]), *(turn + e for e in no_spot)]
                for other_way in (0.0, spot_turn + np.pi):
                    if all(_turned(other_way - t) for t in tried):  # a turn not tried yet
                        tried.append(other_way)
                        turned_spot = self._buffer_spot(net_hm, seg, grasp, avoid=avoid, turn=other_way,
                                                        keep_off=keep_off)
                        if turned_spot is not None:
                            aside.append(("BUFFER", ("place", *turned_spot, grasp.theta + other_way)))
            aside.append(("RETURN", ("place", grasp.x, grasp.y, grasp.theta)))
            if place.kind != "BIN" and spot is not None:
                # A goal object is binned only when nothing else can be planned: other spots
                # first, away from the one refused, the object turned a quarter and end for
                # end. A Phillips screwdriver whose goal, buffer spot and pick-up spot were all
                # refused (the planner found no path, or no IK, with it in the hand) went to the
                # bin, and the episode was lost (Table 3, 20 objects, position graph, episode 1
                # at 3733d4c).
                refused = [*avoid, (spot[0], spot[1], OTHER_SPOT_APART)]
                for extra in (e for e in OTHER_SPOT_TURNS if e not in no_spot):  # (from the goal's turn)
                    other = self._buffer_spot(net_hm, seg, grasp, avoid=refused, turn=turn + extra, keep_off=keep_off)
                    if other is not None:
                        elsewhere.append(("BUFFER", ("place", other[0], other[1], grasp.theta + turn + extra)))
                        refused.append((other[0], other[1], OTHER_SPOT_APART))
        discard = [("DISCARD", ("bin",))]
        if place.kind == "BIN":
            # No path to the bin with it (a long box held near its end): set it down rather
            # than open the jaw in the air. Let go from the lift height, a sugar box fell over
            # and lay wider than the jaw (16-20 selective episode 2); put back, the same box met
            # its neighbours on the way down, and the free spot comes first.
            return plan + discard + aside
        # A goal object must not end in the bin because a placement failed: rather on another's
        # spot, when it cannot be set aside either, then at other spots, turned, and last put
        # back touching the neighbours it stood against (PLACE_TOUCH_ALLOWANCE).
        put_back = [("PUT_BACK", ("place", grasp.x, grasp.y, grasp.theta))]
        plan.extend(aside + intruding + elsewhere + put_back + discard)
        return plan

    @staticmethod
    def _concrete(kind, then, grasp, grasp_yaw):
        if kind == "DISCARD":
            return Action("DISCARD"), "no match in the goal image (or no placement left): to the bin", kind
        _, x, y, yaw = then
        yaw = yaw + (grasp_yaw - grasp.theta)  # the executed grasp may be theta + pi
        why = {"PLACE": "goal spot free: place it",
               "PLACE_TURNED": "goal spot free, but not reachable at the goal's yaw: place it turned",
               "BUFFER": "goal spot occupied (or placing failed): buffer it",
               "RETURN": "no placement reachable: put it back where it was",
               "PUT_BACK": "no other placement reachable: put it back where it was, touching its neighbours",
               "SET_DOWN": "no path to the bin with it: set it down in free space, to pick it up again"}[kind]
        slack = GOAL_PLACE_SLACK if kind in ("PLACE", "PLACE_TURNED") else SET_ASIDE_SLACK
        return Action("PLACE", float(x), float(y), 0.0, float(yaw), slack=slack, disturb=kind == "PUT_BACK"), why, kind

    def _other_goal_spots(self, goal: int | None, nxt) -> dict | None:
        """Goal index -> that goal object's mask in the goal image widened by GOAL_SPOT_ROOM,
        for every goal object but `goal` that is not at its goal yet (one that is stands in the
        planning scene itself). None for an object not in the goal: it goes to the bin."""
        if goal is None:
            return None
        cells = int(np.ceil(GOAL_SPOT_ROOM / self.grid.resolution))
        home = _home_goals(nxt)
        spots = {}
        for g in nxt.goal_segments:
            if g.index == goal or g.index in home:
                continue
            if g.index not in self._goal_spots:
                self._goal_spots[g.index] = _dilate(g.mask, cells)
            spots[g.index] = self._goal_spots[g.index]
        return spots

    def _spots_taken(self, seg, grasp, x, y, turn, goal_spots) -> dict:
        """Goal index -> the area (m^2) of each goal spot that the object's seen footprint
        would cover placed with the TCP at (x, y), turned by `turn` about the grasp point."""
        if not goal_spots:
            return {}
        r, k = self._placed_cells(seg, grasp, x, y, turn)
        cell_area = self.grid.resolution ** 2
        return {g: float(spot[r, k].sum()) * cell_area for g, spot in goal_spots.items() if spot[r, k].any()}

    def _placed_cells(self, seg, grasp, x, y, turn) -> tuple[np.ndarray, np.ndarray]:
        """The heightmap cells (rows, columns) that the object's seen footprint would cover
        placed with the TCP at (x, y), turned by `turn` about the grasp point."""
        rows, cols = np.nonzero(seg.mask)
        px, py = self.grid.to_world(rows, cols)
        c, s = np.cos(turn), np.sin(turn)
        dx, dy = px - grasp.x, py - grasp.y
        r, k = self.grid.to_cell(x + c * dx - s * dy, y + s * dx + c * dy)
        inside = self.grid.inside(r, k)
        return r[inside], k[inside]

    @staticmethod
    def _risky_refinement(grasp, seg, key, nxt, memory) -> bool:
        """Whether `grasp` would take up a goal object placed at its goal before and seen within
        REFINE_OFFSET of it, far from its middle (more than REFINE_OFF_CENTRE from its seen
        centre) or standing taller than TOPPLE_HEIGHT: more likely to make its placement worse
        than better."""
        offset = _goal_offset(seg, nxt)
        if memory.goal_placements.get(key, 0) < 1 or offset is None or offset > REFINE_OFFSET:
            return False
        return seg.max_height > TOPPLE_HEIGHT or \
            float(np.hypot(grasp.x - seg.world_xy[0], grasp.y - seg.world_xy[1])) > REFINE_OFF_CENTRE

    @staticmethod
    def _settled(key, seg, nxt, memory) -> bool:
        """A goal object placed at its goal MAX_GOAL_PLACEMENTS times, seen within
        SETTLE_OFFSET of its goal object's centre and covering at least SETTLE_AREA of its
        outline: left where it is."""
        goal = _matched_goal(seg, nxt)
        if memory.goal_placements.get(key, 0) < MAX_GOAL_PLACEMENTS or goal is None:
            return False
        return _offset_to(seg, goal) <= SETTLE_OFFSET and seg.area >= SETTLE_AREA * goal.area

    def _resting_on_it(self, points, segments, own, keys, key, memory) -> int | None:
        """The segment of an object the motion layer says rests on segment `own` (`points`: the
        (x, y) of each one's outline centre): under the point, else the nearest within
        ON_TOP_REACH; not one asked MAX_LIFT_OFF_ASKS times to come off it, or out of attempts."""

        def may_go_first(i) -> bool:
            return i != own and memory.lift_off_asks.get((key, keys[i]), 0) < MAX_LIFT_OFF_ASKS and \
                memory.attempts.get(keys[i], 0) < MAX_ATTEMPTS_PER_OBJECT

        return self._segment_at(points, segments, may_go_first)

    def _segment_at(self, points, segments, may, reach: float = ON_TOP_REACH) -> int | None:
        """The segment of the object the motion layer names by a point ((x, y) of its outline
        centre; `points` in its order of preference): the one under the point, else the nearest
        within `reach` (a banana's centre lies off its outline); only segments `may(i)` allows."""
        for x, y in points:
            row, col = (int(v) for v in self.grid.to_cell(x, y))
            under = [i for i, s in segments.items() if self.grid.inside(row, col) and s.mask[row, col]]
            if under:
                if may(under[0]):
                    return under[0]
                continue
            best, nearest = None, reach
            for i, s in segments.items():
                rows, cols = np.nonzero(s.mask)
                if not may(i) or not len(rows):
                    continue
                cx, cy = self.grid.to_world(rows, cols)
                d = float(np.min(np.hypot(cx - x, cy - y)))
                if d < nearest:
                    best, nearest = i, d
            if best is not None:
                return best
        return None

    def _ask_for_room(self, key, seg, segments, keys, memory, named=()) -> bool:
        """After MAKE_ROOM_AFTER_ROUNDS decisions in a row in which no grasp of `seg` could be
        planned, ask for a neighbour in the way to be moved aside (at the next decision): the
        one the refused grasps would have met (`named`: points from their `in_the_way`), else
        the nearest tall enough for the hand's body or within ROOM_REACH."""
        rounds, moved = memory.blocked_rounds.get(key, (0, None))
        rounds = rounds + 1 if moved == self._moved.get(key, 0) else 1
        memory.blocked_rounds[key] = (rounds, self._moved.get(key, 0))
        if rounds < MAKE_ROOM_AFTER_ROUNDS:
            return False
        # Named first: in Table 3 (10 objects, accessibility graph, episode 13 at e5dee1f) a
        # pudding box's pre-grasps met a mustard bottle 6 cm away, and room was asked of a low
        # marker nearer to it, twice, until the step budget was spent.
        neighbour = self._segment_at(named, segments, lambda i: i != seg.index and self._may_make_room(
            keys.get(i), key, memory))
        if neighbour is None:
            neighbour = self._neighbour_in_the_way(key, seg.mask, seg.max_height, seg.index, segments, keys, memory,
                                                   near=ROOM_REACH)
        if neighbour is None:
            return False
        self._make_room(keys[neighbour], key, seg.world_xy, memory)
        memory.blocked_rounds.pop(key)
        memory.attempts[key] -= 1  # nothing was done to it
        return True

    @staticmethod
    def _crowded_out_back(memory, sites, site_keys) -> None:
        """Where one of `sites` (of actions that changed the scene, on the objects
        `site_keys`) lies within REPLAN_RADIUS of the goal spot an object was set aside from
        (AgentMemory.crowded_out), an action on another object, its neighbours there may have
        gone (its own coming and going leaves them as they were): it waits no longer
        (`crowded_waits`), and the attempts it spent being set aside are given back,
        MAX_CROWDED_OUT_RETURNS times at most per object."""
        for key, (spent, (x, y), returned) in list(memory.crowded_out.items()):
            if not any(k != key and np.hypot(sx - x, sy - y) < REPLAN_RADIUS for (sx, sy), k in zip(sites, site_keys)):
                continue
            memory.crowded_waits.discard(key)
            if spent and returned < MAX_CROWDED_OUT_RETURNS and key in memory.attempts:
                memory.attempts[key] = max(0, memory.attempts[key] - spent)
                memory.crowded_out[key] = (0, (x, y), returned + 1)

    @staticmethod
    def _crowded_waits(key, memory) -> bool:
        """Whether an object set aside from a crowded goal spot still waits for a change there
        (`_crowded_out_back` ends the wait): the others go first, for one of them may be what
        crowds it; with nothing else to take, it is taken all the same."""
        return key in memory.crowded_waits

    def _ask_for_room_at_goal(self, held: HeldPlan, memory) -> None:
        """The held goal object was set aside after every placement at its goal met a
        neighbour: ask for the neighbour in the way of its goal spot (in the image it was
        picked up from, where the neighbours stand as they do now) to be moved aside."""
        nxt = self._nxt
        goal = _goal_index(held.object_key)
        spot = None if nxt is None else next((g for g in nxt.goal_segments if g.index == goal), None)
        own = held.decision.get("chosen_segment")
        segments, keys = ({}, {}) if nxt is None else self._keyed_segments(nxt, memory)
        if spot is None or own not in segments:
            return
        neighbour = self._neighbour_in_the_way(held.object_key, spot.mask, segments[own].max_height, own, segments,
                                               keys, memory, near=ROOM_REACH)
        if neighbour is not None:
            self._make_room(keys[neighbour], held.object_key, spot.world_xy, memory)

    @staticmethod
    def _make_room(neighbour: str, key: str, xy, memory, why: str = ROOM_FOR_HAND) -> None:
        memory.make_room[neighbour] = (key, tuple(float(v) for v in xy), why)
        memory.room_asked.setdefault(key, set()).add(neighbour)

    @staticmethod
    def _room_not_made(room_for, key, memory) -> None:
        """The neighbour `key`, asked to make room for `room_for`, could not (no buffer spot
        free and its own goal taken, only a push to offer, or nothing): it may be asked again
        once the scene has changed (`AgentMemory.could_not_make_room` until then; asked again at
        once, the same decision came round: a large marker asked a sugar box five times over,
        spending an attempt each time, replayed from Table 3, 20 objects, graph none, episode 5
        at 1baf4ae). Asked once only, a mug whose handle lay over a plum's goal, with a lemon
        on its own goal, was never asked again after the lemon had gone to the bin; the plum
        was given up (accessibility graph, episode 5 at 1baf4ae)."""
        if room_for is not None:
            memory.room_asked.get(room_for, set()).discard(key)
            memory.could_not_make_room.add(key)

    def _still_aside(self, k, memory) -> bool:
        """Whether the object keyed `k`, moved aside to make room for another, still waits for
        it: that one has not moved since and has attempts left."""
        aside = memory.aside_for.get(k)
        if aside is None:
            return False
        other, moved = aside
        return self._moved.get(other, 0) == moved and memory.attempts.get(other, 0) < MAX_ATTEMPTS_PER_OBJECT

    def _may_make_room(self, k, key, memory) -> bool:
        """May the object keyed `k` be asked to make room for `key`? Not one moved aside for
        something that it still waits for (`_still_aside`), out of attempts, asked to make room
        for this object before, one this object was asked to make room for while their goal
        spots lie near each other (`_goals_near`), or one that could not make room in this
        scene. A mustard bottle moved to its goal to make room for a cup stayed "aside" long
        after the cup had gone home (its wait is ended only when it is next considered, and an
        object at its goal never is), so it was never asked to make room for a sugar box
        refused at its goal beside it, the box's nearest tall neighbour once a Rubik's cube had
        made room; the box was given up (Table 3, 10 objects, unsequenced, episode 7 at
        835c076)."""
        return not (self._still_aside(k, memory) or memory.attempts.get(k, 0) >= MAX_ATTEMPTS_PER_OBJECT or
                    k in memory.could_not_make_room or k in memory.room_asked.get(key, ()) or
                    (key in memory.room_asked.get(k, ()) and self._goals_near(k, key)))

    def _goals_near(self, k, key) -> bool:
        """Whether the goal spots of the objects keyed `k` and `key` come within MAKE_ROOM_REACH
        of each other, so that the hand may not fill both and the two would trade places for
        ever making room for each other; True where either has no goal spot seen. Apart, one
        asked to make room for the other may ask it back: a Rubik's cube once asked to make room
        for a sugar box was later boxed in by that box at its goal, in the corner, its grasps
        all against the box; the box was never asked to make room, though the cube's goal lay
        31 cm from the box's, and the cube was given up (Table 3, 20 objects, position graph,
        episode 15 at 1baf4ae, rebuilt at 6c77e6f)."""
        from scipy.ndimage import distance_transform_edt

        goals = [] if self._nxt is None else self._nxt.goal_segments
        spots = [next((g.mask for g in goals if x and g.index == _goal_index(x)), None) for x in (k, key)]
        if any(m is None or not m.any() for m in spots):
            return True
        reach = distance_transform_edt(~spots[0]) * self.grid.resolution
        return float(reach[spots[1]].min()) <= MAKE_ROOM_REACH

    def _neighbour_in_the_way(self, key, mask, height, own, segments, keys, memory, near=0.0) -> int | None:
        """The nearest segment (other than `own`, the object's) whose outline comes within
        MAKE_ROOM_REACH of `mask` and that stands tall enough to meet the hand's body over an
        object `height` tall held or grasped there, or comes within `near` of it at any height;
        one that `_may_make_room`."""
        from scipy.ndimage import distance_transform_edt

        reach = distance_transform_edt(~mask) * self.grid.resolution
        tall = height / 2 + HAND_BODY_ABOVE_TCP
        best, nearest = None, np.inf
        for i, s in segments.items():
            if i == own or not s.mask.any() or not self._may_make_room(keys.get(i), key, memory):
                continue
            d = float(reach[s.mask].min())
            if d < nearest and ((s.max_height >= tall and d <= MAKE_ROOM_REACH) or d <= near):
                best, nearest = i, d
        return best

    def _waits_for(self, key: str, nxt, memory: AgentMemory) -> bool:
        """Whether an object set aside for others still waits: for goal objects whose spots
        its turns would have taken, until they are home or out of attempts; moved aside to make
        room for an object, until that one has moved or is out of attempts."""
        if key in memory.aside_for:
            if self._still_aside(key, memory):
                return True
            del memory.aside_for[key]
        pending = memory.yielded.get(key)
        if not pending:
            return False
        home = _home_goals(nxt)
        return any(g not in home and memory.attempts.get(f"goal:{g}", 0) < MAX_ATTEMPTS_PER_OBJECT
                   and f"goal:{g}" not in memory.deferred for g in pending)

    def _tall_waits(self, index, nxt, memory) -> bool:
        """Whether a goal object would stand, at its goal, in the hand's way to a lower goal
        object's goal still to be filled: the goal spots within MAKE_ROOM_REACH of each other,
        this one tall enough to meet the hand's body over the other (as `_neighbour_in_the_way`
        counts it). Placed first, a mustard bottle 6.5 cm from a flat screwdriver's goal left
        no placement of the screwdriver there that the planner could find (the hand met the
        bottle at every yaw); the screwdriver ended 8.8 cm off (Table 3, 10 objects, no graph,
        episode 0). The oracle's look-ahead orders them the same way. Waiting only puts it
        behind the others: with nothing else to do, it goes."""
        from scipy.ndimage import distance_transform_edt

        goal = nxt.goal_of.get(index)
        spots = {g.index: g for g in nxt.goal_segments}
        spot = spots.get(goal)
        if spot is None or not spot.mask.any():
            return False
        home, present = _home_goals(nxt), {g for g in nxt.goal_of.values() if g is not None}
        reach = None
        for other in spots.values():
            k = f"goal:{other.index}"
            if other.index == goal or other.index in home or other.index not in present or not other.mask.any() or \
                    spot.max_height < other.max_height / 2 + HAND_BODY_ABOVE_TCP or \
                    memory.attempts.get(k, 0) >= MAX_ATTEMPTS_PER_OBJECT or k in memory.deferred:
                continue
            if reach is None:
                reach = distance_transform_edt(~spot.mask) * self.grid.resolution
            if float(reach[other.mask].min()) <= MAKE_ROOM_REACH:
                return True
        return False

    def _buffer_spot(self, net_hm, seg, grasp, avoid=(), turn: float = 0.0, keep_off=None):
        """Where to set the object down aside: the TCP (x, y) nearest the grasp at which the
        object's own outline (its segment, turned by `turn` about the grasp point) and the open
        fingers keep BUFFER_CLEARANCE from everything on the table now and WORKSPACE_MARGIN
        inside the workspace, and the hand's body clears what stands taller than its underside
        at the grasp's height. Best, the outline and fingers keep GOAL_HAND_ROOM from every
        object of the goal image and the hand's body clears the goal image's tall objects too;
        then BUFFER_CLEARANCE from the goal image's objects; failing that, the spot that covers
        the least of them (the one whose goal it lies on is then an occupant, cleared first).
        `avoid`: (x, y, radius) discs the TCP keeps out of; `keep_off`: heightmap cells kept
        clear of as the table's objects are. None: no spot.
        (A disc about the grasp point stood in for the outline before: a 21 cm screwdriver
        held by its handle needed a free disc 30 cm across, and among ten goal objects no spot
        was ever free: it was put back, or binned, Table 3 at 36cf1b6.)"""
        grid = self.net_grid
        mask = downsample_mask(seg.mask, 2, grid.shape)
        rows, cols = np.nonzero(mask)
        if not len(rows):
            return None
        xs, ys = grid.to_world(rows, cols)
        c, s = np.cos(turn), np.sin(turn)
        outline = np.stack([c * (xs - grasp.x) - s * (ys - grasp.y), s * (xs - grasp.x) + c * (ys - grasp.y)], axis=1)
        # The hand at its yaw then: the open fingers either side of the TCP (the jaw opens on
        # letting go), and the hand's body above them, which only what stands taller meets.
        yaw = grasp.theta + turn
        close = np.array([np.sin(yaw), -np.cos(yaw)])
        def rectangle(u, u_range, half_across):  # offsets from the TCP, sampled on the finer grid
            return np.stack(_rectangle_points(self.grid, 0.0, 0.0, u, u_range, (-half_across, half_across)), axis=1)

        fingers = np.concatenate([rectangle(side * close, (FINGER_FROM, FINGER_TO), FINGER_HALF_WIDTH)
                                  for side in (1, -1)])
        hand = rectangle(close, (-HAND_HALF_LENGTH, HAND_HALF_LENGTH), HAND_HALF_WIDTH)
        low, body = _footprint_kernel(np.concatenate([outline, fingers]), grid), _footprint_kernel(hand, grid)
        margin = int(np.ceil(WORKSPACE_MARGIN / grid.resolution))
        inside = np.zeros(grid.shape, bool)
        inside[margin:-margin, margin:-margin] = True
        clearance = int(np.ceil(BUFFER_CLEARANCE / grid.resolution))
        own = _dilate(mask, 2)
        table = self._taken_cells(net_hm, seg, own)
        if keep_off is not None:
            table = table | downsample_mask(keep_off, 2, grid.shape)
        above_hand = grasp.z + HAND_ABOVE_TCP
        tall_now = _dilate((net_hm.height > above_hand) & ~own, 1)
        # What will stand there: a tall goal object set down beside the buffered object later
        # boxes the hand out of its regrasp (Table 3, 20 objects, graph none, episode 1 at
        # 534ed6c: a Rubik's cube buffered 1.6 cm from the sugar box's goal was never grasped
        # again, the hand meeting the box at both of the cube's axes).
        tall_later = tall_now | _dilate(self._goal_height > above_hand, 1)

        gx, gy = grid.to_world(*np.indices(grid.shape))
        distance = np.hypot(gx - grasp.x, gy - grasp.y)
        for ax, ay, radius in avoid:
            distance[np.hypot(gx - ax, gy - ay) < radius] = np.inf
        near_table = _dilate(table, clearance) | ~inside
        # Clear of the goal image by GOAL_HAND_ROOM where it can be, else by BUFFER_CLEARANCE:
        # the fingers that set a goal object down at its goal reach past its outline (Table 3,
        # 20 objects, accessibility graph, episode 1 at 534ed6c: a cube and a pudding box
        # buffered 1.5 cm from a lying sugar box's goal footprint refused its placement at
        # every yaw; the box was set aside on the lemon's goal, and both were lost).
        bases = [np.where(_covers(near_table | _dilate(self._goal_occupied, int(np.ceil(room / grid.resolution))),
                                  low, 1.0) > 0, np.inf, distance) for room in (GOAL_HAND_ROOM, BUFFER_CLEARANCE)]
        # Failing a spot clear of the goal image, the fewest goal-image cells first, then the
        # nearest (distances are under 1e3 m).
        bases.append(np.where(_covers(near_table, low, 1.0) > 0, np.inf,
                              _covers(self._goal_occupied, low, 0.0) * 1e3 + distance))
        # TCP cells where the hand's body would meet what stands tall (later, then now): each
        # correlation once, not once per tier.
        hand_blocked = [_covers(tall, body, 0.0) > 0 for tall in (tall_later, tall_now)]
        for base in bases:
            for blocked in hand_blocked:
                score = np.where(blocked, np.inf, base)
                if np.isfinite(score).any():
                    r, k = np.unravel_index(int(np.argmin(score)), score.shape)
                    return float(gx[r, k]), float(gy[r, k])
        return None

    def _key(self, seg, goal) -> str:
        """Who an object is, across steps: its goal object, or for an object not in the goal its
        look (mean colour and height, coarsely), which survives being pushed around."""
        if goal is not None:
            return f"goal:{int(goal)}"
        r, g, b = (int(round(c / 40)) for c in seg.mean_color)
        return f"none:{r}{g}{b}:{int(round(seg.max_height / 0.02))}"


class _Plan(list):
    """The held object's (kind, then) options, with the goal spots its turns left free."""

    yields_to: frozenset = frozenset()


def _why_left_alone(key: str, memory) -> str:
    """Why an object is no longer tried: its goal spot held by what nothing can clear until the
    scene changes, or its attempts used up."""
    if key in memory.deferred:
        return "waits for its goal spot"
    return f"{memory.attempts.get(key, 0)} attempts"


def _nothing_left(nxt) -> str:
    """Why the episode ends when the sequencing finds nothing to move: done, unless some goal
    object was not seen on the table at all (it left the camera's view, or lies hidden)."""
    matched = {g for g in nxt.goal_of.values() if g is not None}
    unseen = sorted(int(g.index) for g in nxt.goal_segments if g.index not in matched)
    if unseen:
        return (f"stopped: nothing left to move, but goal objects {unseen} of the goal image are not seen on the "
                "table")
    return "done: every goal object matched at its goal, nothing else on the table"


def _turned_offset(seg, grasp, turn: float, about=None) -> np.ndarray:
    """Where the object's seen centre (or the point `about`, world x, y) lies from the TCP once
    the object, held at the grasp point, has turned by `turn`."""
    point = seg.world_xy if about is None else about
    return place_footprint(np.subtract(point, (grasp.x, grasp.y))[None], 0.0, 0.0, turn)[0]


def _turned(angle: float) -> bool:
    """Whether `angle` (rad) is more than a few degrees from no turn at all."""
    return abs(float(np.arctan2(np.sin(angle), np.cos(angle)))) > np.radians(UNTURNED_DEG)


def _home_goals(nxt) -> set:
    """Goal indices of the goal objects matched at their goal."""
    return {nxt.goal_of.get(i) for i in nxt.at_goal}


def _matched_goal(seg, nxt):
    """The goal image's segment matched to `seg` (None: no match)."""
    goal = nxt.goal_of.get(seg.index)
    return None if goal is None else next((g for g in nxt.goal_segments if g.index == goal), None)


def _goal_offset(seg, nxt) -> float | None:
    """How far (m) the segment's centre lies from its matched goal object's centre (None: no match)."""
    goal = _matched_goal(seg, nxt)
    return None if goal is None else _offset_to(seg, goal)


def _offset_to(seg, goal) -> float:
    """How far (m) the segment's centre lies from the goal segment's centre."""
    return float(np.hypot(*np.subtract(seg.world_xy, goal.world_xy)))


def _near_goal(seg, nxt) -> bool:
    """Whether a goal object is seen within SETTLE_TOLERANCE of its goal."""
    offset = _goal_offset(seg, nxt)
    return offset is not None and offset <= SETTLE_TOLERANCE


def _grasp_only(seg, nxt) -> str | None:
    """The selector's `force` for an object: "GRASP" for a goal object near its goal, else None."""
    return "GRASP" if _near_goal(seg, nxt) else None


def _push_keep_out(nxt) -> np.ndarray | None:
    """Heightmap cells that pushes keep out of (None: none): the objects at or near their goal
    (matched within SETTLE_TOLERANCE), and those standing so tall for their width that an
    object pushed into them would tip them over (`topples_when_pushed_into`)."""
    keep_out = None
    for s in nxt.current_segments:
        if s.index in nxt.at_goal or _near_goal(s, nxt) or topples_when_pushed_into(s):
            keep_out = s.mask.copy() if keep_out is None else keep_out | s.mask
    return keep_out


def _goal_index(key: str) -> int | None:
    """The goal object an object key names (`_key`), or None for an object not in the goal."""
    return int(key.split(":", 1)[1]) if key.startswith("goal:") else None


def _agree_with_goal(place: PlaceDecision, seg, grasp, goal_segment) -> PlaceDecision:
    """Check a PLACE against the matched goal object's mask and centre, from the images.

    Turn: where laying the object's mask onto the goal mask (perception/registration.py)
    clearly prefers another turn than the placer's (a long tool matched end for end), that
    turn is taken, and the place follows from the goal's centre. Centre: where the object's
    centre (the grasp point at (x, y), the object turned about it) would land farther from the
    goal object's centre than the sequencing's at-goal tolerance, the place moves so that the
    centres coincide; otherwise the agent would put the object back where it is, see it off
    its goal and pick it up again."""
    if place.kind != "PLACE" or goal_segment is None:
        return place
    changes = {}
    reg = register(seg.mask, goal_segment.mask)
    if reg.best_overlap >= REGISTRATION_MIN_OVERLAP and \
            reg.overlap_at(place.rotation) < reg.best_overlap - REGISTRATION_MARGIN:
        changes["rotation"] = reg.best
        changes["turn_from_registration"] = (reg.overlap_at(place.rotation), reg.best_overlap)
    turn = changes.get("rotation", place.rotation)
    turned = _turned_offset(seg, grasp, turn)
    miss = float(np.hypot(*(np.array([place.x, place.y]) + turned - np.asarray(goal_segment.world_xy))))
    if miss > AT_GOAL_TOLERANCE or "rotation" in changes:  # the placer's place was for its own turn
        changes["x"], changes["y"] = (float(v) for v in np.asarray(goal_segment.world_xy) - turned)
        changes["centre_correction"] = miss
    return replace(place, **changes) if changes else place


def _changed_the_scene(action, record) -> bool:
    """Whether an executed action moved anything: each one does but a push that failed its
    success signal (it changed too little of the depth image). After such a push the scene is
    the one the refused plans were refused in, and they are not offered again."""
    return bool(record.executed) and not (action.kind == "PUSH" and not record.success)


def _loggable(why: dict) -> dict:
    """The selector's account without its maps (those stay in the trace, not the JSON log)."""
    return {k: v for k, v in why.items() if k != "qchoice"}


def _footprint_kernel(offsets: np.ndarray, grid) -> np.ndarray:
    """World offsets from the TCP (N x 2) as a square 0/1 kernel of grid cells centred on the TCP's."""
    cells = np.unique(np.round(offsets[:, ::-1] / grid.resolution).astype(int), axis=0)  # (row: y, col: x)
    reach = int(np.abs(cells).max())
    kernel = np.zeros((2 * reach + 1, 2 * reach + 1))
    kernel[cells[:, 0] + reach, cells[:, 1] + reach] = 1.0
    return kernel


def _covers(cells: np.ndarray, kernel: np.ndarray, outside: float) -> np.ndarray:
    """For the TCP at each cell, how many of the kernel's cells fall on `cells` (beyond the
    grid: `outside` each), by FFT correlation."""
    from scipy.signal import fftconvolve

    reach = kernel.shape[0] // 2
    padded = np.pad(cells.astype(float), reach, constant_values=outside)
    return np.round(fftconvolve(padded, kernel[::-1, ::-1], mode="valid"))


def _dilate(mask: np.ndarray, cells: int) -> np.ndarray:
    from scipy.ndimage import binary_dilation

    return binary_dilation(mask, iterations=cells) if mask.any() else mask
