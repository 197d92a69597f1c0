"""`tamp-rearr bench`: the paper's Table 2 settings and Table 3 ablation, in parallel, resumable.

A benchmark is a set of cells (a scenario, a policy, optionally a scene-graph override), each
run for `seeds` seeds (the scenario's seed + 0, 1, ...) x `episodes` episodes. One job is one
episode; jobs run in worker processes on this machine, or as Ray tasks on a cluster when an
address is given. Every episode writes its folder through `eval.runner` (steps.jsonl as it
goes, result.json last), so a killed benchmark resumes where it stopped: finished episodes
are read back, not rerun. An episode that raises inside a worker is a failed episode with its
traceback, and the benchmark goes on.

Output in the benchmark folder: `bench.json` (every cell: per-seed and pooled figures),
`bench.md` (completion mean +- std over seeds, position and rotation error and planning
steps, each beside the paper's figure and, where the oracle was run, the oracle's) and
`completion.png`, `steps.png`.
"""

from __future__ import annotations

import contextlib
import functools
import json
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tamp_rearr.config import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

# The paper's figures (Table 2: completion %, position error cm; Table 3: planning steps).
PAPER_TABLE2 = {
    "table2_3to7": (96.67, 1.67, 1.29),
    "table2_3to7_swap": (90.00, 3.00, 2.99),
    "table2_3to7_selective": (97.33, 0.67, 1.41),
    "table2_3to7_selective_swap": (97.00, 1.00, 1.81),
    "table2_16to20_clutter_selective": (85.67, 2.33, 1.64),
    "table2_16to20_clutter_selective_swap": (82.33, 2.67, 1.22),
}
# The paper's "no scene graph" row is no sequencing at all ("the robot picks the next object
# only based on PUSH and GRASP Q-value estimates"): our "unsequenced". Our "none" (Algorithm 2
# over the vertices alone, which still clears the table first) has no figure in the paper.
PAPER_TABLE3 = {("table3_10objects", "unsequenced"): 35.13, ("table3_10objects", "position"): 19.94,
                ("table3_10objects", "accessibility"): 15.61, ("table3_20objects", "unsequenced"): 45.22,
                ("table3_20objects", "position"): 29.29, ("table3_20objects", "accessibility"): 25.45}
TABLE3_CELLS = [(s, g) for s in ("table3_10objects", "table3_20objects")
                for g in ("unsequenced", "none", "position", "accessibility")]


@dataclass(frozen=True)
class Cell:
    table: str  # "table2" or "table3"
    scenario: str  # scenario file stem
    policy: str
    scene_graph: str | None = None  # Table 3's override of sequencing.scene_graph

    @property
    def name(self) -> str:
        graph = f"_{self.scene_graph}" if self.scene_graph else ""
        return f"{self.scenario}{graph}_{self.policy}"


def cells_for(tables=("table2", "table3"), policies=("agent",), only=None) -> list[Cell]:
    out = []
    for policy in policies:
        if "table2" in tables:
            out += [Cell("table2", s, policy) for s in PAPER_TABLE2]
        if "table3" in tables:
            out += [Cell("table3", s, policy, g) for (s, g) in TABLE3_CELLS]
    if only:
        out = [c for c in out if any(o in c.name for o in only)]
    return out


def cell_scenario(cell: Cell, seed_offset: int, scenarios_dir: Path = SCENARIOS):
    sc = load_scenario(Path(scenarios_dir) / f"{cell.scenario}.yaml")
    sc = replace(sc, seed=sc.seed + seed_offset, policy=cell.policy)
    if cell.scene_graph:
        sc = replace(sc, sequencing=replace(sc.sequencing, scene_graph=cell.scene_graph))
    return sc


def episode_folder(out: Path, cell: Cell, seed_offset: int, index: int) -> Path:
    return Path(out) / cell.name / f"seed_{seed_offset}" / f"episode_{index:04d}"


@functools.cache
def code_version() -> str:
    """The commit this worker's code came from (`+dirty` when the tree had changes), so a
    benchmark that resumes across code changes says which episodes ran on what; "unknown"
    outside a checkout. Read once per worker, at its first episode, when it imports the code."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "tamp_rearr",
                                "models", "scenarios"], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def run_job(job) -> dict:
    """One episode in a worker: (cell, seed offset, index, out, scenarios_dir) -> its result row.
    Never raises: a failure comes back as a row with `error`."""
    cell, seed_offset, index, out, scenarios_dir = job
    start = time.perf_counter()
    version = code_version()
    try:
        from tamp_rearr.eval.runner import run_scenario

        sc = cell_scenario(cell, seed_offset, scenarios_dir)
        folder = episode_folder(out, cell, seed_offset, index).parent
        summary = run_scenario(sc, index + 1, folder, cell.policy, indices=[index], write_summary=False)
        row = summary["episodes"][-1]
    except Exception as exc:  # the worker must survive whatever one episode does
        row = {"index": index, "completed": False, "error": "".join(traceback.format_exception(exc)),
               "wall_s": time.perf_counter() - start}
    row.setdefault("code_version", version)
    folder = episode_folder(out, cell, seed_offset, index)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "result.json").write_text(json.dumps(row, indent=1))
    return {"cell": cell.name, "seed": seed_offset, **row}


def _worker_init():
    """One torch thread per worker: the workers already share the cores."""
    import torch

    torch.set_num_threads(1)


@contextlib.contextmanager
def _terminate_on_sigterm():
    """`kill` of the benchmark (SIGTERM) takes its workers down with it: SIGTERM becomes
    SystemExit, so the pool's `with` terminates them. Without this the parent died alone and
    its workers went on running their episodes, unseen, competing for the cores."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _finished(out, cell, seed, index):
    folder = episode_folder(out, cell, seed, index)
    f = folder / "result.json"
    if not f.is_file():
        return None
    row = json.loads(f.read_text())
    if "pushes" not in row:  # recorded before results counted pushes: count them in the step log
        row["pushes"] = _executed_pushes(folder)
    return row


def _executed_pushes(folder: Path) -> int | None:
    from tamp_rearr.errors import TampRearrError
    from tamp_rearr.eval.runner import read_step_log

    try:
        steps = read_step_log(folder)
    except TampRearrError:  # no step log
        return None
    return sum(1 for st in steps if st.get("executed") and (st.get("action") or {}).get("kind") == "PUSH")


def run_bench(cells: list[Cell], seeds: int, episodes: int, out: Path, workers: int = 2,
              ray_address: str | None = None, scenarios_dir: Path = SCENARIOS, progress: bool = True,
              report_only: bool = False) -> dict:
    """`report_only`: run nothing; the tables and plots from the episodes finished in `out` (a
    run in progress, or records copied elsewhere, such as docs/bench/)."""
    out = Path(out)
    if report_only:
        if not out.is_dir():
            from tamp_rearr.errors import TampRearrError

            raise TampRearrError(f"--report: no benchmark folder {out}")
        return write_report(cells, seeds, episodes, out)
    out.mkdir(parents=True, exist_ok=True)
    # Episode-major order: every cell gets its i-th episode before any gets its (i+1)-th, so a
    # benchmark stopped early still has a comparable count in every cell.
    jobs = [(c, s, i, str(out), str(scenarios_dir)) for s in range(seeds) for i in range(episodes) for c in cells]
    todo = [j for j in jobs if _finished(out, j[0], j[1], j[2]) is None]
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="episodes", disable=not progress)
    if todo:
        if ray_address:
            _run_ray(todo, ray_address, bar)
        elif workers <= 1:
            for j in todo:
                run_job(j)
                bar.update(1)
        else:
            import multiprocessing as mp

            with _terminate_on_sigterm(), mp.get_context("spawn").Pool(
                    workers, initializer=_worker_init, maxtasksperchild=8) as pool:
                for _ in pool.imap_unordered(run_job, todo):
                    bar.update(1)
    bar.close()
    return write_report(cells, seeds, episodes, out)


def write_report(cells, seeds, episodes, out: Path) -> dict:
    report = aggregate(cells, seeds, episodes, out)
    (out / "bench.json").write_text(json.dumps(report, indent=1))
    (out / "bench.md").write_text(markdown(report))
    plot(report, out)
    return report


def _run_ray(todo, address, bar):
    try:
        import ray
    except ImportError as exc:
        from tamp_rearr.errors import TampRearrError

        raise TampRearrError("--ray-address needs Ray: pip install -c constraints.txt -e '.[cluster]'") from exc
    ray.init(address=address)
    remote = ray.remote(num_cpus=1)(_ray_job)
    pending = [remote.remote(j) for j in todo]
    while pending:
        done, pending = ray.wait(pending)
        bar.update(len(done))


def _ray_job(job):
    _worker_init()
    return run_job(job)


def aggregate(cells, seeds, episodes, out) -> dict:
    from tamp_rearr.eval.runner import summarise

    report = {"seeds": seeds, "episodes_per_seed": episodes, "cells": [], "code_versions": {}}
    for c in cells:
        per_seed, rows = [], []
        for s in range(seeds):
            got = [r for r in (_finished(out, c, s, i) for i in range(episodes)) if r is not None]
            got = [{"grasps": 0, "grasp_successes": 0, **r, "seed": s} for r in got]
            rows += got
            if got:
                per_seed.append(summarise(got))
        for r in rows:
            v = r.get("code_version", "unknown")
            report["code_versions"][v] = report["code_versions"].get(v, 0) + 1
        pooled = summarise(rows) if rows else {}
        comp = [p["completion"] for p in per_seed if p.get("completion") is not None]
        report["cells"].append({
            "cell": c.name, "table": c.table, "scenario": c.scenario, "policy": c.policy,
            "scene_graph": c.scene_graph, "episodes": len(rows),
            "mean_objects": (float(np.mean([r["objects"] for r in rows if "objects" in r]))
                             if any("objects" in r for r in rows) else None),
            "completion_mean": float(np.mean(comp)) * 100 if comp else None,
            "completion_std": float(np.std(comp)) * 100 if comp else None,
            "pooled": pooled, "per_seed": per_seed,
            "errors": [r["error"].strip().splitlines()[-1] for r in rows if r.get("error")],
            "not_completed": {f"seed {r['seed']} episode {r['index']}": shortfalls(r)
                              for r in rows if not r.get("completed")},
            # Completed by the paper's planar test with a target lying on its side at its goal.
            "completed_toppled": {f"seed {r['seed']} episode {r['index']}": toppled
                                  for r in rows if r.get("completed")
                                  for toppled in [[o["name"] for o in r.get("outcomes", []) if o.get("toppled")]]
                                  if toppled},
            "paper": PAPER_TABLE2.get(c.scenario) if c.table == "table2" else PAPER_TABLE3.get((c.scenario, c.scene_graph)),
        })
    return report


def shortfalls(row: dict) -> list[str]:
    """Why an episode did not complete, in the paper's terms: each target off its goal by more
    than the tolerance, each non-target left out of the bin, the step budget or the agent giving
    up, an error."""
    out = []
    if row.get("error"):
        out.append("raised: " + row["error"].strip().splitlines()[-1])
    for o in row.get("outcomes", []):
        if o["target"] and not o.get("placed"):
            err = o.get("position_error")
            out.append(f"target {o['name']} " + (f"{100 * err:.1f} cm from its goal" if err is not None else "lost")
                       + (" (in the bin)" if o.get("in_bin") else ""))
        elif not o["target"] and not o["in_bin"]:
            out.append(f"non-target {o['name']} not in the bin")
    if row.get("budget_reached"):
        out.append(f"step budget reached ({row.get('planning_steps')} actions)")
    elif (row.get("stop_reason") or "").startswith(("gave up", "stopped")):
        out.append("the agent " + row["stop_reason"])
    return out


def _f(v, digits=2):
    return "-" if v is None else f"{v:.{digits}f}"


def markdown(report) -> str:
    cells = report["cells"]
    oracle = {(c["scenario"], c["scene_graph"]): c for c in cells if c["policy"] == "oracle"}
    lines = [f"Seeds: {report['seeds']}, episodes per seed: {report['episodes_per_seed']}. Completion over all "
             "episodes (mean +- std over seeds); errors and steps over completed episodes.", ""]
    if report.get("code_versions"):
        lines += ["Episodes by commit: " + ", ".join(f"{v} ({n})" for v, n in sorted(report["code_versions"].items())) + ".", ""]
    t2 = [c for c in cells if c["table"] == "table2" and c["policy"] != "oracle"] or [c for c in cells if c["table"] == "table2"]
    if t2:
        lines += ["| setting | episodes | completion % | paper % | oracle % | position error cm | paper cm | "
                  "rotation error deg | planning steps | grasp success % |", "|" + "---|" * 10]
        for c in t2:
            p, o = c["pooled"], oracle.get((c["scenario"], None))
            paper = c["paper"] or (None, None, None)
            spread = f" +- {_f(c['completion_std'])}" if report["seeds"] > 1 else ""  # no spread from one seed
            lines.append(
                f"| {c['scenario']} ({c['policy']}) | {c['episodes']} | {_f(c['completion_mean'])}{spread} "
                f"| {_f(paper[0])} +- {_f(paper[1])} | {_f(o['completion_mean']) if o else '-'} "
                f"| {_f(p.get('position_error_cm'))} | {_f(paper[2])} | {_f(p.get('rotation_error_deg'))} "
                f"| {_f(p.get('planning_steps'), 1)} | {_f(100 * p['grasp_success'] if p.get('grasp_success') is not None else None, 1)} |")
        lines.append("")
    t3 = [c for c in cells if c["table"] == "table3"]
    if t3:
        lines += ["| Table 3 cell | episodes | completion % | planning steps (every action) | grasps + pushes "
                  "| paper steps |", "|---|---|---|---|---|---|"]
        for c in t3:
            lines.append(f"| {c['scenario']}, graph {c['scene_graph']} ({c['policy']}) | {c['episodes']} "
                         f"| {_f(c['completion_mean'])} | {_f(c['pooled'].get('planning_steps'), 1)} "
                         f"| {_f(c['pooled'].get('grasp_push_steps'), 1)} | {_f(c['paper'])} |")
        lines += ["", "Planning steps count every executed action (PUSH, GRASP, PLACE); grasps + pushes counts a "
                  "grasp and the placement after it as one, which the paper's Table 3 appears to do (ten targets "
                  "in 15.61 steps is fewer than a GRASP and a PLACE each).", ""]
    missed = [(c["cell"], k, v) for c in cells for k, v in c.get("not_completed", {}).items()]
    if missed:
        lines += ["Episodes not completed, and why:", ""]
        lines += [f"- {cell}, {k}: {'; '.join(v) or 'no shortfall recorded'}" for cell, k, v in missed] + [""]
    toppled = [(c["cell"], k, v) for c in cells for k, v in c.get("completed_toppled", {}).items()]
    if toppled:
        lines += ["Episodes completed (by the paper's planar test) with a target lying toppled at its goal:", ""]
        lines += [f"- {cell}, {k}: {', '.join(v)}" for cell, k, v in toppled] + [""]
    errs = [(c["cell"], e) for c in cells for e in c["errors"]]
    if errs:
        lines += ["Episodes that raised (recorded as failed):", ""] + [f"- {n}: {e}" for n, e in errs] + [""]
    return "\n".join(lines)


def plot(report, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t2 = [c for c in report["cells"] if c["table"] == "table2" and c["completion_mean"] is not None]
    if t2:
        fig, ax = plt.subplots(figsize=(9, 4))
        x = np.arange(len(t2))
        ax.bar(x - 0.2, [c["completion_mean"] for c in t2], 0.4, yerr=[c["completion_std"] for c in t2],
               label="ours (measured)")
        ax.bar(x + 0.2, [c["paper"][0] for c in t2], 0.4, yerr=[c["paper"][1] for c in t2], label="paper")
        ax.set_xticks(x, [f"{c['scenario'].replace('table2_', '')}\n{c['policy']}" for c in t2], fontsize=7)
        ax.set_ylabel("task completion %")
        ax.set_ylim(0, 105)
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "completion.png", dpi=120)
        plt.close(fig)
    rows = [c for c in report["cells"] if c["pooled"].get("planning_steps") is not None and c["mean_objects"]]
    if rows:
        fig, ax = plt.subplots(figsize=(7, 4))
        for c in rows:
            ax.scatter([c["mean_objects"]], [c["pooled"]["planning_steps"]], label=c["cell"])
        ax.set_xlabel("objects in the initial scene (mean)")
        ax.set_ylabel("planning steps (completed episodes)")
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / "steps.png", dpi=120)
        plt.close(fig)
