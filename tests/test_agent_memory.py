"""The agent's memory survives the step log: what it tried, set aside and asked for comes back
as it was, so an episode gone on from a logged step (`tamp-rearr from-step`) goes on as the
agent stood then."""

import json

import pytest

from tamp_rearr.policy.action_selection import ObjectHistory
from tamp_rearr.policy.agent_memory import AgentMemory, memory_from_json, memory_to_json


def _a_memory_with_something_in_every_field() -> AgentMemory:
    history = ObjectHistory(grasp_failures=1, plan_failures=2, pushes=1, failed_grasps=[(0.41, -0.12, 3), (0.4, 0.1, None)],
                            failed_pushes=[(0.5, 0.0, 1.5707963267948966)], last_xy=(0.41, -0.12),
                            in_the_way=[(0.45, -0.1)])
    return AgentMemory(
        attempts={"goal:0": 3, "none:441:2": 1}, histories={"goal:0": history}, buffered={"goal:0"},
        deferred={"goal:3"}, grasp_blocked={"none:441:2"}, whereabouts={0: (120, 88), 3: (40, 200)},
        yielded={"goal:0": {3, 5}}, blocked_rounds={"goal:3": (2, 1)},
        make_room={"none:441:2": ("goal:3", (0.52, 0.08), "hand")}, room_asked={"goal:3": {"none:441:2"}},
        aside_for={"none:441:2": ("goal:3", 1)}, goal_placements={"goal:0": 1}, goal_overlap={"goal:0": 0.0912},
        may_disturb={"goal:3"}, lift_off_asks={("goal:3", "none:441:2"): 1})


def test_every_field_of_the_memory_comes_back_from_the_log_as_it_was():
    memory = _a_memory_with_something_in_every_field()
    logged = json.loads(json.dumps(memory_to_json(memory, sites=[(0.4, 0.1)], moved={"goal:0": 2}, idle=0)))
    back, extra = memory_from_json(logged)
    assert back == memory
    # A push that failed to plan is compared as a tuple when it is proposed again.
    assert (0.5, 0.0, 1.5707963267948966) in back.history("goal:0").failed_pushes
    assert extra == {"sites": [(0.4, 0.1)], "moved": {"goal:0": 2}, "idle": 0}


def test_a_memory_with_a_field_this_version_does_not_know_is_refused_by_name():
    logged = memory_to_json(AgentMemory())
    logged["memory"]["forgotten_field"] = 1
    with pytest.raises(ValueError, match="forgotten_field"):
        memory_from_json(logged)
