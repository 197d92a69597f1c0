"""A logged episode can be rebuilt just before any of its steps, and a policy goes on from there."""

import json

import numpy as np
import pytest

from tamp_rearr.cli import main

SCENARIO = """\
name: two_objects
seed: 3
episodes: 1
step_budget: 20
policy: oracle
objects: {source: builtin, split: all}
episode: {initial_objects: [2, 2], goal_objects: [2, 2], selective: false, swap: false, clutter: false}
"""


@pytest.fixture(scope="module")
def logged_episode(tmp_path_factory):
    """An oracle episode of two objects, run and logged as `tamp-rearr run` logs it."""
    root = tmp_path_factory.mktemp("from_step")
    (root / "two.yaml").write_text(SCENARIO)
    assert main(["run", str(root / "two.yaml"), "--out", str(root / "run")]) == 0
    folder = root / "run" / "episode_0000"
    steps = [json.loads(line) for line in (folder / "steps.jsonl").read_text().splitlines()]
    return folder, steps


def _after_first_grasp(steps) -> int:
    """The step after the first grasp that held something: the arm holds it then."""
    return next(s["step"] for s in steps if s["action"]["kind"] == "GRASP" and s["success"]) + 1


def test_a_restored_episode_stands_as_logged_and_goes_on_holding_what_it_held(logged_episode, tmp_path):
    from tamp_rearr.config import load_scenario
    from tamp_rearr.eval.runner import run_from_step
    from tamp_rearr.sim.env import SimEnv

    folder, steps = logged_episode
    k = _after_first_grasp(steps)
    env = SimEnv(load_scenario(folder.parents[1] / "two.yaml"))
    env.restore(0, steps[:k])
    logged, now = steps[k - 1]["state"]["world"]["objects"], env.snapshot()["world"]["objects"]
    assert sorted(now) == sorted(logged)
    for name in logged:
        assert np.allclose(now[name][:3], logged[name][:3], atol=2e-6), name
    assert env.holding and env.steps_taken == k

    row = run_from_step(folder, k, tmp_path / "went_on", env=env)
    assert row["completed"], row
    assert row["from_step"] == k and row["policy"] == "oracle"
    went_on = [json.loads(line) for line in (tmp_path / "went_on" / "steps.jsonl").read_text().splitlines()]
    assert went_on[:k] == steps[:k]  # the steps before are kept as they were
    assert [s["step"] for s in went_on[k:]] == list(range(k, len(went_on)))
    # It goes on with the object in the hand: it puts it down, it does not grasp again first.
    assert went_on[k]["action"]["kind"] in ("PLACE", "DISCARD", "RELEASE")
    assert row["planning_steps"] == sum(1 for s in went_on if s["executed"])


def test_from_step_names_what_is_wrong_with_its_input(logged_episode, tmp_path, capsys):
    folder, steps = logged_episode
    assert main(["from-step", str(folder), str(len(steps) + 5)]) == 2
    assert f"step {len(steps) + 5} is not in its log" in capsys.readouterr().err
    assert main(["from-step", str(tmp_path), "1"]) == 2
    assert f"{tmp_path / 'scenario.json'}: not there" in capsys.readouterr().err
    k = _after_first_grasp(steps)
    assert main(["from-step", str(folder), str(k), "--policy", "agent"]) == 2
    assert f"go on from step {k - 1} (that grasp) instead" in capsys.readouterr().err
    assert not any(folder.glob("from_step_*"))
