"""The privileged oracle solves episodes end to end through the primitives."""

import json

from conftest import SCENARIOS
from tamp_rearr.cli import main


def test_oracle_completes_a_small_episode_with_a_swap(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "quickstart.yaml"), "--episodes", "1", "--out", str(out), "--policy", "oracle"]) == 0
    row = json.loads((out / "episode_0000" / "result.json").read_text())
    assert row["swaps"] >= 1 and row["targets"] < row["objects"]
    assert row["completed"], row
    assert row["position_error_cm"] < 5.0  # the completion tolerance; a lying marker rolls a little on release
    steps = [json.loads(line) for line in (out / "episode_0000" / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == row["steps_logged"] and any(s["action"]["kind"] == "DISCARD" for s in steps)
    summary = json.loads((out / "results.json").read_text())["summary"]
    assert summary["completion"] == 1.0
    assert "completion 100.00 %" in capsys.readouterr().out


def test_a_goal_placement_that_cannot_be_planned_is_tried_at_yaws_that_look_the_same_then_turned():
    # 3-7 swap episodes 12 and 17: a gelatin box and a strawberry went from their pick-up spot to
    # their unreachable goal yaw and back three times each, and both episodes were lost.
    from types import SimpleNamespace

    import numpy as np
    from pydrake.math import RigidTransform, RollPitchYaw

    from tamp_rearr.policy.oracle import MAX_PLACEMENTS, OraclePolicy, goal_yaws
    from tamp_rearr.sim.metrics import yaw_error
    from tamp_rearr.types import PlanarPose

    tried = []

    class Env:  # the goal's yaw and its half-turn cannot be planned; the next one can
        budget_left = 20

        def execute(self, action, decision):
            tried.append(decision["why"])
            return SimpleNamespace(executed=len(tried) == 3)

    oracle = OraclePolicy()
    oracle.placements = {}
    state = {"models": {"box": SimpleNamespace(symmetry=2)},
             "X_TO": RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.03])}  # held straight under the TCP
    assert oracle._place_home(Env(), state, "box", PlanarPose(0.5, 0.1, 0.0, 0.3), {"object": "box"})
    assert tried == ["target to its goal"] * 2 + ["target to its goal, turned (its goal's yaw cannot be planned)"]
    assert oracle.placements["box"] == MAX_PLACEMENTS  # home by position: not placed again for its yaw
    # The yaws: the goal's, those the symmetry makes the same, then turned ones; a round object
    # looks the same at every yaw.
    box = goal_yaws(0.3, 2)
    assert [t for _, t in box[:2]] == [False, False] and yaw_error(box[1][0], 0.3, 2) < 1e-9 and all(t for _, t in box[2:])
    assert not any(t for _, t in goal_yaws(0.3, 0))



def test_a_held_target_whose_goal_no_yaw_reached_goes_to_a_buffer_without_trying_them_again():
    # 3-7 swap episode 17: each time round, the seven placements that had just failed were tried
    # a second time before the strawberry went to a buffer.
    from types import SimpleNamespace

    import numpy as np
    from pydrake.math import RigidTransform, RollPitchYaw

    from tamp_rearr.policy.oracle import OraclePolicy
    from tamp_rearr.types import PlanarPose

    tried = []

    class Env:
        budget_left = 20

        def execute(self, action, decision):
            tried.append(decision["why"])
            return SimpleNamespace(executed=decision["why"] == "held target to a buffer")

    oracle = OraclePolicy()
    oracle.placements, oracle.goal_failed = {}, "box"
    oracle._goal_blockers = lambda name, state: []
    oracle._buffer_spot = lambda name, state: (0.4, 0.0, 0.0)
    state = {"held": "box", "models": {"box": SimpleNamespace(symmetry=2)},
             "spec": SimpleNamespace(non_targets=[], goal_poses={"box": PlanarPose(0.5, 0.1, 0.0, 0.3)}),
             "poses": {"box": PlanarPose(0.6, -0.1, 0.0, 0.0)},
             "X_TO": RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.03])}
    oracle._settle_held(Env(), state, {})
    assert tried == ["held target to a buffer"]
    oracle.goal_failed, tried[:] = None, []  # a fresh hold: its goal is tried first
    oracle._settle_held(Env(), state, {})
    assert tried[0] == "target to its goal" and tried[-1] == "held target to a buffer"
