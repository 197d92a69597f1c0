"""The learned agent end to end on the simulated Panda, with the shipped weights: it sees
images only, and must finish small episodes (one of them with a swap)."""

import pytest

from tamp_rearr.graphs.sequencing import MODELS

needs_weights = pytest.mark.skipif(not (MODELS / "placer.pt").is_file(), reason="models/placer.pt not trained yet")


def _run(tmp_path, episode: dict, seed: int):
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.eval.runner import run_scenario

    sc = scenario_from_dict({"name": "agent_test", "seed": seed, "step_budget": 24, "policy": "agent",
                             "objects": {"split": "all"}, "episode": episode})
    return run_scenario(sc, 1, tmp_path / "run")["episodes"][0]


@needs_weights
@pytest.mark.slow
def test_the_agent_completes_a_three_object_episode(tmp_path):
    row = _run(tmp_path, {"initial_objects": [3, 3], "goal_objects": [3, 3], "selective": False, "swap": False,
                          "clutter": False}, seed=1)
    assert row["error"] is None, row["error"]
    assert row["completed"], row["outcomes"]
    assert row["position_error_cm"] < 5.0


@needs_weights
@pytest.mark.slow
def test_the_agent_completes_a_selective_episode_with_a_swap(tmp_path):
    row = _run(tmp_path, {"initial_objects": [4, 4], "goal_objects": [2, 2], "selective": True, "swap": True,
                          "clutter": False}, seed=2)
    assert row["error"] is None, row["error"]
    assert row["swaps"] >= 1
    assert row["completed"], row["outcomes"]

    # Gone on from its last decision with the hand empty, it knows what it placed already.
    from tamp_rearr.eval.runner import read_step_log, run_from_step
    from tamp_rearr.policy.agent_memory import memory_from_json

    folder = tmp_path / "run" / "episode_0000"
    steps = read_step_log(folder)
    assert all("memory" in s for s in steps)
    k = max(i for i, s in enumerate(steps) if i > 0 and memory_from_json(s["memory"])[0].goal_placements
            and steps[i - 1]["state"]["held"] is None)
    again = run_from_step(folder, k, tmp_path / "went_on")
    assert again["memory_restored"] and again["error"] is None, again["error"]
    assert again["completed"], again["outcomes"]


def test_the_agent_reads_no_simulator_state():
    """The agent's module must not reach around the Env interface for ground truth."""
    import inspect

    from tamp_rearr.policy import agent

    source = inspect.getsource(agent)
    for forbidden in ("privileged_", "env.world", "env.episode", "env.robot", "env.models", "planar_pose"):
        assert forbidden not in source, forbidden
