"""Run a scenario's episodes with a policy; write results and step logs as they happen.

Per episode: `episode_NNNN/steps.jsonl` (one StepRecord a line, appended after every
action, so an interrupted run loses nothing it did), `result.json` (written last: its
presence marks the episode finished, and a rerun skips it) and `preview.png`. For the whole
run: `results.json` with every finished episode and the summary.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from tamp_rearr.config import Scenario
from tamp_rearr.sim.episode import preview_image


def make_policy(name: str, scenario: Scenario):
    """The policy a scenario's `policy` names: the learned agent (its weights load here, so a
    missing file fails before any world is built) or the privileged oracle."""
    if name == "oracle":
        from tamp_rearr.policy.oracle import OraclePolicy

        return OraclePolicy()
    if name == "agent":
        from tamp_rearr.policy.agent import SelectiveRearrangementAgent

        return SelectiveRearrangementAgent(scenario)
    from tamp_rearr.errors import ScenarioError

    raise ScenarioError(f"unknown policy {name!r}; accepted: agent, oracle")


def summarise(results: list[dict]) -> dict:
    """Paper-style figures: completion over all episodes; errors and steps over completed ones."""
    done = [r for r in results if r["completed"]]

    def mean(key, rows):
        vals = [r[key] for r in rows if r.get(key) is not None]
        return float(np.mean(vals)) if vals else None

    grasps = sum(r["grasps"] for r in results)
    return {
        "episodes": len(results),
        "completion": float(np.mean([r["completed"] for r in results])) if results else None,
        "position_error_cm": mean("position_error_cm", done),
        "rotation_error_deg": mean("rotation_error_deg", done),
        "planning_steps": mean("planning_steps", done),
        # The paper's count, as far as its Table 3 shows: ten targets in 15.61 steps is fewer than
        # a GRASP and a PLACE each, so a grasp and the placement after it are one step there.
        "grasp_push_steps": mean("grasp_push_steps", [dict(r, grasp_push_steps=r["grasps"] + r["pushes"])
                                                      for r in done if r.get("pushes") is not None]),
        "position_error_cm_all": mean("position_error_cm", results),
        "grasp_success": (sum(r["grasp_successes"] for r in results) / grasps) if grasps else None,
        "wall_s_per_episode": mean("wall_s", results),
        "failed_with_error": sum(1 for r in results if r.get("error")),
    }


def run_scenario(scenario: Scenario, episodes: int, out: Path, policy_name: str | None = None, meshcat=None,
                 progress=None, indices=None, write_summary: bool = True, record: bool = False) -> dict:
    """Episodes `indices` (default 0..episodes-1) of a scenario; `write_summary=False` leaves
    results.json alone (for benchmark workers sharing a folder). `record`: each episode also
    writes `replay.html`, a self-contained Meshcat replay (a Meshcat server is started if none
    is given)."""
    from tamp_rearr.sim.env import SimEnv

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policy_name = policy_name or scenario.policy
    env = None
    policy = None
    results = []
    try:
        for index in (range(episodes) if indices is None else indices):
            folder = out / f"episode_{index:04d}"
            result_file = folder / "result.json"
            if result_file.is_file():
                results.append(json.loads(result_file.read_text()))
                continue
            if policy is None:  # before building the world: a bad name or missing weights fail at once
                policy = make_policy(policy_name, scenario)
            if env is None:
                if record and meshcat is None:
                    from tamp_rearr.viz.meshcat_server import start_meshcat

                    meshcat = start_meshcat()
                env = SimEnv(scenario, meshcat=meshcat)
            results.append(_run_episode(env, policy, index, folder, policy_name, record))
            if progress is not None:
                progress(results[-1])
    finally:
        summary = {"scenario": scenario.name, "policy": policy_name, "summary": summarise(results),
                   "episodes": results}
        if write_summary:
            (out / "results.json").write_text(json.dumps(summary, indent=1))
    return summary


def _run_episode(env, policy, index: int, folder: Path, policy_name: str, record: bool = False) -> dict:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    env.reset(index)
    cv2.imwrite(str(folder / "preview.png"), cv2.cvtColor(preview_image(env.episode), cv2.COLOR_RGB2BGR))
    log_file = (folder / "steps.jsonl").open("w")
    recorder = None
    if record:
        from tamp_rearr.viz.replay import ReplayRecorder

        recorder = ReplayRecorder(env.world)
        recorder.start()

    def on_step(step):
        log_file.write(json.dumps(step.to_json()) + "\n")
        log_file.flush()
        if recorder is not None:
            recorder.on_step(step, env.last_trajectories)

    env.on_step = on_step
    error = None
    try:
        policy.run(env)
    except KeyboardInterrupt:
        log_file.close()
        raise
    except Exception as exc:  # an episode that breaks is recorded as failed, with why
        import traceback

        error = "".join(traceback.format_exception(exc))
    log_file.close()
    if recorder is not None:
        recorder.finish(folder / "replay.html")
    result = env.result()
    grasps = [s for s in env.log if s.action["kind"] == "GRASP" and s.executed]
    row = {
        "index": index, "policy": policy_name, "completed": result.completed,
        "position_error_cm": result.position_error_cm, "rotation_error_deg": result.rotation_error_deg,
        "planning_steps": result.planning_steps, "steps_logged": len(env.log),
        "grasps": len(grasps), "grasp_successes": sum(1 for s in grasps if s.success),
        "pushes": sum(1 for s in env.log if s.action["kind"] == "PUSH" and s.executed),
        "objects": len(env.episode.spec.objects), "targets": len(env.episode.spec.targets),
        "swaps": len(env.episode.spec.swaps), "budget_reached": env.budget_left <= 0,
        "sim_s": float(sum(s.sim_time for s in env.log)), "wall_s": time.perf_counter() - start,
        "plan_times": [t for s in env.log for t in s.plan_times],
        "outcomes": [o.__dict__ for o in result.objects], "error": error,
        # Why the policy stopped (the agent: done, gave up, or out of steps), for reading misses.
        "stop_reason": "raised an error" if error else getattr(policy, "stop_reason", None),
        "events": [e for s in env.log for e in s.events],
    }
    (folder / "result.json").write_text(json.dumps(row, indent=1))
    return row
