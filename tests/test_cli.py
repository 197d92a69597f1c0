import json

import pytest

from conftest import SCENARIOS
from tamp_rearr.cli import main


def test_generate_writes_previews_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["generate", str(SCENARIOS / "quickstart.yaml"), "--episodes", "1", "--out", str(out)]) == 0
    folder = out / "episode_0000"
    assert (folder / "preview.png").is_file() and (folder / "spec.json").is_file()
    spec = json.loads((folder / "spec.json").read_text())
    assert spec["swaps"] and len(spec["targets"]) < len(spec["objects"])
    mtime = (folder / "spec.json").stat().st_mtime_ns
    assert main(["generate", str(SCENARIOS / "quickstart.yaml"), "--episodes", "1", "--out", str(out)]) == 0
    assert (folder / "spec.json").stat().st_mtime_ns == mtime
    assert "skipped" in capsys.readouterr().out


def test_bad_scenario_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("episode: {swap: maybe}\n")
    assert main(["generate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "episode.swap" in err and "Traceback" not in err


def test_agent_without_weights_names_the_file_and_the_train_command(tmp_path):
    from tamp_rearr.config import load_scenario
    from tamp_rearr.errors import AssetError
    from tamp_rearr.policy.agent import SelectiveRearrangementAgent

    scenario = load_scenario(SCENARIOS / "quickstart.yaml")
    with pytest.raises(AssetError) as info:
        SelectiveRearrangementAgent(scenario, models_dir=tmp_path)
    assert str(tmp_path / "placer.pt") in str(info.value) and "tamp-rearr train placer" in str(info.value)
