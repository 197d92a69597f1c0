"""The Q-map benchmark's records: a long full-arm run keeps its episodes, reports from them,
and never mixes episodes of other Q-network weights into one table."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_qnet", ROOT / "benchmarks" / "bench_qnet.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def record(folder: Path, index: int, weights, grasps=4, held=3, pushes=1, cleared=4):
    folder.mkdir(parents=True, exist_ok=True)
    row = {"index": index, "objects": 5, "grasps": grasps, "grasp_successes": held, "pushes": pushes,
           "cleared": cleared, "lost": 0, "stop": "done", "error": None, "wall_s": 10.0,
           "decision_s": [0.5, 0.7], "weights": weights, "code_version": "abc1234"}
    (folder / f"episode_{index:04d}.json").write_text(json.dumps(row))


def test_the_report_is_made_from_the_recorded_episodes_alone(bench, tmp_path):
    folder = bench.cell_dir(tmp_path, "panda", "heuristic", 5, 11)
    record(folder, 0, None)
    record(folder, 1, None, grasps=6, held=6, pushes=0, cleared=5)
    record(folder, 7, None)  # outside the episodes asked for: not counted
    out = bench.run_cell("panda", "heuristic", 5, 3, 11, 0, records=tmp_path, report_only=True)
    assert out["episodes"] == 2
    assert out["grasp_success"] == pytest.approx(9 / 10)
    assert out["actions_per_object"] == pytest.approx(11 / 9)
    assert out["decision_ms"] == pytest.approx(600)


def test_records_of_other_weights_are_refused_naming_the_file(bench, tmp_path):
    weights = tmp_path / "qnet.pt"
    weights.write_bytes(b"one set of weights")
    folder = bench.cell_dir(tmp_path, "panda", "qnet", 5, 11)
    record(folder, 0, "0123456789ab")
    with pytest.raises(SystemExit, match=r"episode_0000\.json.*0123456789ab"):
        bench.run_cell("panda", "qnet", 5, 1, 11, 0, records=tmp_path, weights=weights, report_only=True)


def test_each_recorded_episode_keeps_its_step_log_to_read_a_miss_by(bench, tmp_path):
    import gzip

    from tamp_rearr.sim.env import StepRecord

    log = [StepRecord(0, {"kind": "GRASP"}, True, False, "jaw closed on nothing", 0.0),
           StepRecord(1, {"kind": "PUSH"}, True, True, "", 0.0, decision={"chosen_segment": 3})]
    path = tmp_path / "episode_0004.steps.jsonl.gz"
    bench.write_step_log(path, log)
    with gzip.open(path, "rt") as f:
        lines = [json.loads(line) for line in f]
    assert [line["action"]["kind"] for line in lines] == ["GRASP", "PUSH"]
    assert lines[0]["reason"] == "jaw closed on nothing" and lines[1]["decision"]["chosen_segment"] == 3
    assert not list(tmp_path.glob("*.tmp"))
    # The step log is not a record: the report still counts episode_NNNN.json files only.
    assert bench.read_records(tmp_path, None) == {}
    # The full-arm run's lines carry the poses after each step and the memory before it.
    extras = [{"state": {"world": {"objects": {"mug": [0.5, 0.1, 0.0, 1, 0, 0, 0]}}}, "memory": None},
              {"state": {"world": {"objects": {"mug": [0.6, 0.1, 0.0, 1, 0, 0, 0]}}}, "memory": {"memory": {}}}]
    bench.write_step_log(path, log, extras)
    with gzip.open(path, "rt") as f:
        lines = [json.loads(line) for line in f]
    assert lines[1]["state"]["world"]["objects"]["mug"][0] == 0.6 and lines[1]["action"]["kind"] == "PUSH"
