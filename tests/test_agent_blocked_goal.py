"""The agent's swap logic when a goal spot stays blocked, on a scripted scene (no simulator):
the agent's own decision code runs, with perception, the placer and the arm stood in for."""

from types import SimpleNamespace

import numpy as np

from tamp_rearr.config import scenario_from_dict
from tamp_rearr.graphs.sequencing import NextObject
from tamp_rearr.perception.heightmap import HeightmapGrid
from tamp_rearr.perception.segmentation import Segment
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

    def __init__(self, grid, budget=40):
        self.target = _segment(grid, 0, 0.40, -0.15, (200.0, 40.0, 40.0))
        self.occupant = _segment(grid, 1, 0.55, 0.10, (40.0, 40.0, 200.0))
        self.goal = _segment(grid, 0, 0.55, 0.10, (200.0, 40.0, 40.0))
        self.budget, self.log, self.holding = budget, [], False

    # env
    @property
    def budget_left(self):
        return self.budget - len(self.log)

    def goal_observation(self):
        return "goal image"

    def observe(self):
        return "current image"

    def execute(self, action, decision):
        near_target = np.hypot(action.x - self.target.world_xy[0], action.y - self.target.world_xy[1]) < 0.05
        if action.kind == "GRASP":
            success = near_target  # the occupant slips out of every grasp
            self.holding = success
        else:  # PLACE / PUSH: done, but the occupant does not budge
            success = True
            self.holding = False
        self.log.append((action.kind, "target" if near_target else "occupant", decision.get("why")))
        return SimpleNamespace(executed=True, success=success, decision=decision)

    # perception
    def next_object(self, *args, **kwargs):
        return NextObject(chosen=0, mask=self.target.mask, current_segments=[self.target, self.occupant],
                          goal_segments=[self.goal], goal_of={0: 0}, scores={0: 0.9, 1: 0.5},
                          heightmap="heightmap")


class GraspThenPush:
    name = "scripted"

    def decide(self, hm, net_hm, seg, history, force=None):
        kind = "PUSH" if force == "PUSH" else "GRASP"
        return Proposal(kind, seg.world_xy[0], seg.world_xy[1], 0.03, 0.0, "scripted"), {"proposal": kind}


def test_a_buffered_object_whose_goal_stays_blocked_is_not_carried_from_buffer_to_buffer(monkeypatch):
    sc = scenario_from_dict({"name": "blocked_goal", "policy": "agent"})
    grid = HeightmapGrid.for_world(sc.world)
    scene = ScriptedScene(grid)
    monkeypatch.setattr(agent_module, "next_object", scene.next_object)
    monkeypatch.setattr(agent_module, "make_heightmap", lambda obs, g: SimpleNamespace(
        color=np.zeros((*g.shape, 3), np.uint8), height=np.zeros(g.shape, np.float32)))
    agent = SelectiveRearrangementAgent(sc, placer=object(), similarity=lambda a, b: 0.0)
    agent.actions = GraspThenPush()
    # The placer finds the target's goal spot occupied (a swap): BUFFER, at the goal spot.
    monkeypatch.setattr(agent, "_place_decision", lambda net_hm, seg, grasp, goal=None, in_goal=True: PlaceDecision(
        "BUFFER", *scene.goal.world_xy, 0.0, 0.9, 0.4, np.zeros(1), np.zeros(1)))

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
