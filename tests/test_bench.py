"""`tamp-rearr bench`: episodes in parallel workers, resumable, faults recorded, tables written."""

import json
from pathlib import Path

import pytest

from tamp_rearr.eval.bench import Cell, episode_folder, run_bench

TINY = """name: table2_3to7
seed: 3
episodes: 2
step_budget: 6
policy: oracle
objects: {source: builtin, split: all, include: [foam_brick, gelatin_box]}
episode:
  initial_objects: [1, 1]
  goal_objects: [1, 1]
  swap: false
  clutter: false
  selective: false
"""


@pytest.fixture()
def tiny_scenarios(tmp_path):
    folder = tmp_path / "scenarios"
    folder.mkdir()
    (folder / "table2_3to7.yaml").write_text(TINY)
    return folder


@pytest.mark.slow
def test_two_episodes_in_two_workers_then_a_rerun_resumes_without_redoing_them(tmp_path, tiny_scenarios):
    out = tmp_path / "bench"
    cell = Cell("table2", "table2_3to7", "oracle")
    report = run_bench([cell], seeds=1, episodes=2, out=out, workers=2, scenarios_dir=tiny_scenarios, progress=False)
    row = report["cells"][0]
    assert row["episodes"] == 2 and row["completion_mean"] is not None
    assert row["paper"] == (96.67, 1.67, 1.29)
    files = [episode_folder(out, cell, 0, i) / "result.json" for i in range(2)]
    stamps = [f.stat().st_mtime_ns for f in files]
    # As if the benchmark had been killed before its second episode: that one alone is redone.
    files[1].unlink()
    run_bench([cell], seeds=1, episodes=2, out=out, workers=2, scenarios_dir=tiny_scenarios, progress=False)
    assert files[0].stat().st_mtime_ns == stamps[0] and files[1].is_file()
    md = (out / "bench.md").read_text()
    assert "table2_3to7 (oracle)" in md and "96.67" in md
    # Each episode says which commit it ran on, and the table counts them.
    assert json.loads(files[0].read_text())["code_version"] and "Episodes by commit" in md
    assert json.loads((out / "bench.json").read_text())["cells"][0]["episodes"] == 2
    assert (out / "completion.png").is_file()


def test_an_episode_that_raises_is_a_failed_episode_and_the_benchmark_goes_on(tmp_path, tiny_scenarios):
    (tiny_scenarios / "table2_3to7_swap.yaml").write_text(TINY.replace("swap: false", "swap: maybe"))
    out = tmp_path / "bench"
    cell = Cell("table2", "table2_3to7_swap", "oracle")
    report = run_bench([cell], seeds=1, episodes=1, out=out, workers=1, scenarios_dir=tiny_scenarios, progress=False)
    row = report["cells"][0]
    assert row["episodes"] == 1 and row["completion_mean"] == 0.0
    assert any("episode.swap" in e for e in row["errors"])
    md = (out / "bench.md").read_text()
    assert "Episodes that raised" in md
    # The not-completed list says why, per episode.
    assert "table2_3to7_swap_oracle, seed 0 episode 0: raised:" in md and "episode.swap" in md


def test_shortfalls_name_each_object_that_kept_an_episode_from_completing():
    from tamp_rearr.eval.bench import shortfalls

    row = {"completed": False, "budget_reached": True, "planning_steps": 90, "outcomes": [
        {"name": "mug", "target": True, "in_bin": False, "position_error": 0.083, "placed": False},
        {"name": "pear", "target": True, "in_bin": False, "position_error": 0.01, "placed": True},
        {"name": "plum", "target": False, "in_bin": False, "position_error": None, "placed": None},
        {"name": "lemon", "target": False, "in_bin": True, "position_error": None, "placed": None}]}
    assert shortfalls(row) == ["target mug 8.3 cm from its goal", "non-target plum not in the bin",
                               "step budget reached (90 actions)"]
    # An agent that stopped with objects left says so.
    row = {**row, "budget_reached": False, "stop_reason": "gave up: every object left has had its share"}
    assert shortfalls(row)[-1] == "the agent gave up: every object left has had its share"


def test_the_report_lists_completions_with_a_target_lying_toppled_at_its_goal(tmp_path):
    from tamp_rearr.eval.bench import aggregate, markdown

    cell = Cell("table3", "table3_10objects", "agent", "none")
    for index, tilt_flags in ((0, (False, False)), (1, (True, False)), (2, (True, True))):
        folder = episode_folder(tmp_path, cell, 0, index)
        folder.mkdir(parents=True)
        outcomes = [{"name": n, "target": True, "in_bin": False, "position_error": 0.01, "placed": True, "toppled": t}
                    for n, t in zip(("mustard_bottle", "mug"), tilt_flags)]
        (folder / "result.json").write_text(json.dumps(
            {"index": index, "completed": index < 2, "planning_steps": 20, "grasps": 10, "grasp_successes": 10,
             "pushes": 0, "objects": 10, "outcomes": outcomes}))
    report = aggregate([cell], 1, 3, tmp_path)
    assert report["cells"][0]["completed_toppled"] == {"seed 0 episode 1": ["mustard_bottle"]}
    md = markdown(report)
    assert "with a target lying toppled at its goal" in md
    assert "- table3_10objects_none_agent, seed 0 episode 1: mustard_bottle" in md


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


@pytest.mark.slow
@pytest.mark.skipif(not __import__("os").path.isdir("/proc"), reason="reads worker processes from /proc")
def test_a_benchmark_killed_with_sigterm_takes_its_workers_down_with_it(tmp_path, tiny_scenarios):
    import os
    import signal
    import subprocess
    import sys
    import time

    code = ("from pathlib import Path; from tamp_rearr.eval.bench import Cell, run_bench; "
            f"run_bench([Cell('table2', 'table2_3to7', 'oracle')], 1, 2, Path({str(tmp_path / 'bench')!r}), "
            f"workers=2, scenarios_dir=Path({str(tiny_scenarios)!r}), progress=False)")
    bench = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "DRAKE_ALLOW_NETWORK": "none"})
    try:
        deadline = time.time() + 60
        workers: list[int] = []
        while time.time() < deadline and len(workers) < 2:
            time.sleep(0.5)
            workers = [k for k in _children(bench.pid) if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()]
        assert len(workers) == 2, "the benchmark's two workers did not start"
        bench.send_signal(signal.SIGTERM)
        bench.wait(timeout=30)
        time.sleep(1.0)
        alive = [w for w in workers if Path(f"/proc/{w}").exists()
                 and Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"]
        assert not alive, f"workers {alive} outlived the benchmark"
    finally:
        bench.kill()
        for w in workers:
            if Path(f"/proc/{w}").exists():
                os.kill(w, signal.SIGKILL)


def test_shortfalls_name_an_agent_that_stopped_with_a_goal_object_out_of_sight():
    from tamp_rearr.eval.bench import shortfalls

    row = {"outcomes": [], "budget_reached": False,
           "stop_reason": "stopped: nothing left to move, but goal objects [1] of the goal image are not seen"}
    assert shortfalls(row) == ["the agent " + row["stop_reason"]]


def test_table3_counts_a_grasp_and_its_placement_as_one_step_beside_every_action(tmp_path):
    # The paper's Table 3 has ten targets done in 15.61 steps, fewer than a GRASP and a PLACE
    # each: its step is a grasp with its placement, or a push. Records made before results
    # counted pushes have them counted from their step logs.
    import gzip

    from tamp_rearr.eval.bench import aggregate, markdown

    cell = Cell("table3", "table3_10objects", "agent", "accessibility")
    steps = [{"executed": True, "action": {"kind": k}} for k in ("PUSH", "GRASP", "PLACE", "PUSH", "GRASP", "PLACE")]
    steps.append({"executed": False, "action": {"kind": "PUSH"}})  # refused before anything moved
    for index, with_pushes in ((0, True), (1, False)):
        folder = episode_folder(tmp_path, cell, 0, index)
        folder.mkdir(parents=True)
        row = {"index": index, "completed": True, "planning_steps": 6, "grasps": 2, "grasp_successes": 2,
               "objects": 10, "outcomes": []}
        if with_pushes:
            row["pushes"] = 2
        else:
            with gzip.open(folder / "steps.jsonl.gz", "wt") as f:
                f.write("\n".join(json.dumps(s) for s in steps) + "\n")
        (folder / "result.json").write_text(json.dumps(row))
    report = aggregate([cell], 1, 2, tmp_path)
    assert report["cells"][0]["pooled"]["planning_steps"] == 6
    assert report["cells"][0]["pooled"]["grasp_push_steps"] == 4
    assert "| 6.0 | 4.0 | 15.61 |" in markdown(report)


def test_report_writes_the_tables_from_finished_episodes_and_runs_nothing(tmp_path, capsys):
    # Records committed elsewhere (docs/bench/...) or a run in progress: their table, rerunnable
    # by anyone, without an episode being run.
    from tamp_rearr.cli import main

    cell = Cell("table3", "table3_10objects", "agent", "unsequenced")
    folder = episode_folder(tmp_path, cell, 0, 1)
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(
        {"index": 1, "completed": True, "planning_steps": 22, "grasps": 11, "grasp_successes": 11, "pushes": 1,
         "objects": 10, "outcomes": []}))
    args = ["bench", "--tables", "table3", "--only", "table3_10objects", "--seeds", "1", "--episodes", "3",
            "--out", str(tmp_path), "--report"]
    assert main(args) == 0
    out = capsys.readouterr().out
    # The paper's "no scene graph" figure is beside the no-sequencing baseline, not beside
    # Algorithm 2 over the vertices alone ("none"), which the paper did not run.
    assert "| table3_10objects, graph unsequenced (agent) | 1 | 100.00 | 22.0 | 12.0 | 35.13 |" in out
    assert "| table3_10objects, graph none (agent) | 0 | - | - | - | - |" in out
    assert "| table3_10objects, graph position (agent) | 0 |" in out
    assert not episode_folder(tmp_path, cell, 0, 0).exists()  # nothing was run
    assert (tmp_path / "bench.md").is_file()
    assert main([*args[:-3], "--out", str(tmp_path / "missing"), "--report"]) == 2
    assert "no benchmark folder" in capsys.readouterr().err
