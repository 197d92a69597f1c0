"""Run a scenario's episodes with a policy; write results and step logs as they happen.

Per episode: `episode_NNNN/steps.jsonl` (one StepRecord a line, appended after every
action, so an interrupted run loses nothing it did; each line also carries the simulator's
state after its step and, for the agent, the memory it decided the step with), `scenario.json` (the episode's index and scenario), `result.json`
(written last: its presence marks the episode finished, and a rerun skips it) and
`preview.png`. For the whole run: `results.json` with every finished episode and the summary.

`run_from_step` rebuilds a logged episode as it stood before any of its steps and lets a
policy go on from there: reading why an episode was lost no longer costs simulating every
step before the one that matters.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from tamp_rearr.config import Scenario
from tamp_rearr.sim.episode import preview_image

SCENARIO_FILE = "scenario.json"  # in each episode folder: the episode's index and its scenario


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


def run_from_step(source: Path, step: int, out: Path | None = None, policy_name: str | None = None,
                  meshcat=None, record: bool = False, env=None) -> dict:
    """Go on with a logged episode from just before its step `step`: the episode is rebuilt
    from `source` (an episode folder: its scenario and its step log, each line with the state
    the simulator was in after it), put into the state after step `step - 1`, and the policy
    (default: the one that ran it) takes over from there. The agent takes over with the memory
    it began that step's decision with (each line of its log carries it), so it knows what it
    had tried, set aside and asked for; after the last step, and in logs written before lines
    carried it, its memory is fresh (result.json's `memory_restored` says which). The steps
    before are copied into the new log, so `out` (default `source/from_step_NNNN`) holds the
    whole episode, and result.json its outcome. Nothing in `source` is changed."""
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.errors import TampRearrError
    from tamp_rearr.sim.env import SimEnv

    source = Path(source)
    info_file = source / SCENARIO_FILE
    if not info_file.is_file():
        raise TampRearrError(f"{info_file}: not there; {source} is not an episode folder written by this "
                             "version (episode folders name their scenario since the step logs carry states)")
    info = json.loads(info_file.read_text())
    scenario = scenario_from_dict(info["scenario"], str(info_file))
    steps = read_step_log(source)
    if not 0 <= step <= len(steps):
        raise TampRearrError(f"{source}: step {step} is not in its log (steps 0 to {len(steps) - 1}; "
                             f"{len(steps)} goes on after the last)")
    if step > 0 and "state" not in steps[step - 1]:
        raise TampRearrError(f"{source}: step {step - 1} of the log has no state to restore "
                             "(written before step logs carried the simulator's state)")
    if policy_name is None:
        result_file = source / "result.json"
        policy_name = json.loads(result_file.read_text())["policy"] if result_file.is_file() else scenario.policy
    held = steps[step - 1]["state"]["held"] if step > 0 else None
    if held is not None and policy_name == "agent":
        # The agent decides where an object goes when it grasps it; handed one already held,
        # it has no plan for it and would let it go where it hangs.
        grasp = max(s["step"] for s in steps[:step] if s["action"]["kind"] == "GRASP" and s["success"])
        raise TampRearrError(f"{source}: before step {step} the jaw holds {held}, and the agent plans a "
                             f"placement with its grasp; go on from step {grasp} (that grasp) instead")
    policy = make_policy(policy_name, scenario)
    # The agent goes on with the memory it decided step `step` with (steps logged before its
    # memory was: a fresh one). After the last step there is none: it starts afresh.
    memory = steps[step].get("memory") if step < len(steps) else None
    restored = memory is not None and hasattr(policy, "resume_memory")
    if restored:
        policy.resume_memory = memory
    if env is None:
        if record and meshcat is None:
            from tamp_rearr.viz.meshcat_server import start_meshcat

            meshcat = start_meshcat()
        env = SimEnv(scenario, meshcat=meshcat)
    out = Path(out) if out is not None else from_step_folder(source, step)
    return _run_episode(env, policy, info["index"], out, policy_name, record, prefix=steps[:step],
                        memory_restored=restored)


def step_extras(env, policy) -> dict:
    """What a step-log line carries beside the StepRecord: the simulator's state after the step,
    to restore the episode there, and the agent's memory as it began the decision the step
    belongs to, to go on with (`run_from_step`)."""
    memory = getattr(policy, "memory_before_step", None)
    return {"state": env.snapshot(), **({"memory": memory} if memory is not None else {})}


def from_step_folder(source: Path, step: int) -> Path:
    """Where `run_from_step` writes by default."""
    return Path(source) / f"from_step_{step:04d}"


def read_step_log(folder: Path) -> list[dict]:
    """An episode folder's step log (steps.jsonl, or steps.jsonl.gz as docs/bench keeps them)."""
    import gzip

    from tamp_rearr.errors import TampRearrError

    for name, opener in (("steps.jsonl", open), ("steps.jsonl.gz", gzip.open)):
        if (Path(folder) / name).is_file():
            with opener(Path(folder) / name, "rt") as f:
                return [json.loads(line) for line in f if line.strip()]
    raise TampRearrError(f"{folder}: no steps.jsonl or steps.jsonl.gz")


def _run_episode(env, policy, index: int, folder: Path, policy_name: str, record: bool = False,
                 prefix: list | None = None, memory_restored: bool = False) -> dict:
    """One episode into `folder`. `prefix`: the first lines of an earlier step log of the same
    episode, to go on from where they leave it (`run_from_step`; `memory_restored`: the policy
    was given the memory logged with the step it goes on from)."""
    import cv2

    from tamp_rearr.config import scenario_to_dict

    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if prefix is None:
        env.reset(index)
    else:
        env.restore(index, prefix)
    cv2.imwrite(str(folder / "preview.png"), cv2.cvtColor(preview_image(env.episode), cv2.COLOR_RGB2BGR))
    # What it takes to rebuild the episode, and any step of it (`run_from_step`).
    (folder / SCENARIO_FILE).write_text(json.dumps({"index": index, "scenario": scenario_to_dict(env.scenario)}))
    log_file = (folder / "steps.jsonl").open("w")
    for line in prefix or []:
        log_file.write(json.dumps(line) + "\n")
    recorder = None
    if record:
        from tamp_rearr.viz.replay import ReplayRecorder

        recorder = ReplayRecorder(env.world)
        recorder.start()

    def on_step(step):
        log_file.write(json.dumps({**step.to_json(), **step_extras(env, policy)}) + "\n")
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
        **({"from_step": len(prefix), "memory_restored": memory_restored} if prefix is not None else {}),
    }
    (folder / "result.json").write_text(json.dumps(row, indent=1))
    return row
