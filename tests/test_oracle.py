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
