"""Q-map benchmark: clearing clutter with the shipped Q-network, an untrained one, and the
image-geometry heuristic, each inside the full agent (same sequencing, same objects).

Task: cluttered scenes of 10 and 20 objects drawn from all 23 objects (6 of them never seen
in training), nothing in the goal image (an empty table), so the agent sequences objects by
Algorithm 2 and sends every one to the bin; only the action selector
(`perception.actions`) differs. Prints, per selector and size: grasp success (grasps whose
jaw stays open after the lift / grasps executed), pushes per object cleared, actions (grasps
and pushes) per object cleared, objects cleared and lost (pushed off the workspace), and
the selector's time per decision.

    python benchmarks/bench_qnet.py --robot panda --episodes 20 --sizes 10 20 --records runs/qnet_arm
    python benchmarks/bench_qnet.py --robot hand --episodes 20      # the cheap gantry hand
    python benchmarks/bench_qnet.py --agreement 40                  # hand vs arm, same actions

`--records DIR` keeps each finished episode as DIR/<robot>_<selector>_<objects>_seed<seed>/
episode_NNNN.json, with its step log beside it (episode_NNNN.steps.jsonl.gz, to read a miss
by; the full arm's lines also carry the simulator's state after each step and the agent's
memory before it): a rerun skips those and prints the table over all of them, so a run of many
hours can stop and go on (`--report` prints the table from the records alone). `--weights`
takes the Q-network from another file than models/qnet.pt; each record names the weights'
digest, and records of other weights are refused.

`--agreement N` executes N actions (grasps and pushes, alternately, chosen by the shipped
Q-network on the sequenced object) from identical scenes once with the gantry hand and once
with the Panda, and prints how often the outcome (success or not) is the same.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

SCENE = """
name: qnet_bench_{n}
seed: {seed}
episodes: 1000
step_budget: {budget}
policy: agent
objects: {{source: builtin, split: all}}
perception: {{actions: {actions}}}
episode: {{initial_objects: [{n}, {n}], goal_objects: [1, 1], clutter: true, selective: true}}
"""


def scenario(n: int, actions: str, seed: int):
    from tamp_rearr.config import load_scenario

    path = Path(tempfile.mkdtemp()) / f"qnet_bench_{n}.yaml"
    # Budget: a grasp and a drop per object, and as many again for failures and pushes.
    path.write_text(SCENE.format(n=n, seed=seed, budget=4 * n, actions=actions))
    return load_scenario(path)


class ClearTheTable:
    """An env whose goal image is the empty table: every object is to go to the bin."""

    def __init__(self, env):
        self.env = env
        env.world.reset()  # everything parked
        self._empty = env.world.render()

    def goal_observation(self):
        return self._empty

    def __getattr__(self, name):
        return getattr(self.env, name)


class TimedSelector:
    def __init__(self, selector):
        self.selector, self.times = selector, []

    def decide(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.selector.decide(*args, **kwargs)
        self.times.append(time.perf_counter() - start)
        return out


def make_env(robot: str, sc):
    if robot == "hand":
        from tamp_rearr.sim.hand_env import HandEnv

        return HandEnv(sc)
    from tamp_rearr.sim.env import SimEnv

    return SimEnv(sc)


def selector_for(name: str, agent, weights: Path | None = None):
    from tamp_rearr.policy.action_selection import QMapActions
    from tamp_rearr.policy.qnet import QNet, load_qnet

    # The same push stroke and fixtures as the agent's own selector (the scenario's).
    stroke, fixtures = agent.actions.stroke, agent.actions.fixtures
    if name == "untrained":
        import torch

        torch.manual_seed(0)
        return QMapActions(QNet().eval(), agent.net_grid, stroke, fixtures)
    if name == "qnet" and weights is not None:
        return QMapActions(load_qnet(weights), agent.net_grid, stroke, fixtures)
    return agent.actions


def weights_digest(selector: str, weights: Path | None) -> str | None:
    """What a record's Q-network was: the sha256 prefix of its weights file (None: no network
    or the untrained one, which is seeded)."""
    import hashlib

    if selector != "qnet":
        return None
    path = weights or Path(__file__).resolve().parents[1] / "models" / "qnet.pt"
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def cell_dir(records: Path, robot: str, selector: str, n: int, seed: int) -> Path:
    return records / f"{robot}_{selector}_{n}_seed{seed}"


def read_records(folder: Path, digest: str | None) -> dict[int, dict]:
    rows = {}
    for f in sorted(folder.glob("episode_*.json")):
        row = json.loads(f.read_text())
        if row.get("weights") != digest:
            raise SystemExit(f"{f}: recorded with Q-network weights {row.get('weights')}, not {digest}; "
                             f"use another --records folder for other weights")
        rows[row["index"]] = row
    return rows


def lost_objects(env) -> int:
    if hasattr(env, "lost"):
        return len(env.lost)
    # The Panda env reports an object outside the workspace after every step it stays there.
    return len({e.split(" ")[0] for s in env.log for e in s.events if "fell off" in e or "left the workspace" in e})


def run_cell(robot: str, selector: str, n: int, episodes: int, seed: int, first: int,
             records: Path | None = None, weights: Path | None = None, report_only: bool = False) -> dict:
    digest = weights_digest(selector, weights)
    folder = cell_dir(records, robot, selector, n, seed) if records is not None else None
    done = read_records(folder, digest) if folder is not None else {}
    todo = [i for i in range(first, first + episodes) if i not in done]
    if todo and not report_only:
        run_episodes(robot, selector, n, todo, seed, weights, digest, folder, done)
    rows = [done[i] for i in range(first, first + episodes) if i in done]
    return summarise(robot, selector, n, rows)


def run_episodes(robot, selector, n, indices, seed, weights, digest, folder, done) -> None:
    from tamp_rearr.eval.bench import code_version
    from tamp_rearr.eval.runner import step_extras
    from tamp_rearr.policy.agent import SelectiveRearrangementAgent

    sc = scenario(n, "heuristic" if selector == "heuristic" else "qnet", seed)
    agent = SelectiveRearrangementAgent(sc)
    timed = TimedSelector(selector_for(selector, agent, weights))
    agent.actions = timed
    env = make_env(robot, sc)
    task = ClearTheTable(env)  # renders the empty table first: before any episode is posed
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    extras: list = []  # per step: the simulator's state after it and the agent's memory before it
    if hasattr(env, "snapshot"):  # the full-arm env: a miss can be read from the poses it left
        env.on_step = lambda step: extras.append(step_extras(env, agent))
    for index in indices:
        env.reset(index)
        timed.times = []
        extras.clear()
        start = time.perf_counter()
        try:
            agent.run(task)
            error = None
        except Exception as exc:  # a benchmark records a crash and goes on
            error = f"{type(exc).__name__}: {exc}"
        log = env.log
        grasps = [s for s in log if s.action["kind"] == "GRASP" and s.executed]
        pushes = [s for s in log if s.action["kind"] == "PUSH" and s.executed]
        cleared = sum(1 for s in log if s.action["kind"] == "DISCARD" and s.success)
        row = {"index": index, "objects": len(env.episode.spec.objects), "grasps": len(grasps),
               "grasp_successes": sum(s.success for s in grasps), "pushes": len(pushes), "cleared": cleared,
               "lost": lost_objects(env), "stop": getattr(agent, "stop_reason", None), "error": error,
               "wall_s": time.perf_counter() - start, "decision_s": timed.times, "weights": digest,
               "code_version": code_version()}
        done[index] = row
        if folder is not None:  # written whole, then renamed: a killed run leaves no half record
            write_step_log(folder / f"episode_{index:04d}.steps.jsonl.gz", log, extras or None)
            tmp = folder / f"episode_{index:04d}.tmp"
            tmp.write_text(json.dumps(row))
            tmp.replace(folder / f"episode_{index:04d}.json")
        print(json.dumps({"robot": robot, "selector": selector, **{k: v for k, v in row.items() if k != "decision_s"}}),
              flush=True)


def write_step_log(path: Path, log, extras: list | None = None) -> None:
    """The episode's decisions and outcomes (StepRecord lines, compressed), to read a miss by;
    written before the record that marks the episode done. `extras`: more for each line (the
    full-arm run's simulator state after the step and the agent's memory before it)."""
    import gzip

    tmp = path.with_suffix(".tmp")
    with gzip.open(tmp, "wt") as f:
        for i, step in enumerate(log):
            f.write(json.dumps({**step.to_json(), **(extras[i] if extras else {})}) + "\n")
    tmp.replace(path)


def summarise(robot: str, selector: str, n: int, rows: list[dict]) -> dict:
    if not rows:
        return {"robot": robot, "selector": selector, "objects": n, "episodes": 0}
    g = sum(r["grasps"] for r in rows)
    cleared = sum(r["cleared"] for r in rows)
    return {"robot": robot, "selector": selector, "objects": n, "episodes": len(rows),
            "grasp_success": sum(r["grasp_successes"] for r in rows) / g if g else None,
            "pushes_per_object": sum(r["pushes"] for r in rows) / cleared if cleared else None,
            "actions_per_object": (g + sum(r["pushes"] for r in rows)) / cleared if cleared else None,
            "cleared_fraction": cleared / sum(r["objects"] for r in rows),
            "lost_fraction": sum(r["lost"] for r in rows) / sum(r["objects"] for r in rows),
            "errors": sum(r["error"] is not None for r in rows),
            "decision_ms": 1000 * float(np.median(times)) if (times := [t for r in rows for t in r["decision_s"]])
            else None,
            "wall_s_per_episode": float(np.mean([r["wall_s"] for r in rows])),
            "code_versions": sorted({r.get("code_version", "unknown") for r in rows})}


def agreement(count: int, n: int, seed: int) -> dict:
    """The same action from the same scene with the gantry hand and with the Panda."""
    from tamp_rearr.graphs.sequencing import next_object
    from tamp_rearr.perception.heightmap import make_heightmap
    from tamp_rearr.policy.action_selection import ObjectHistory
    from tamp_rearr.policy.agent import SelectiveRearrangementAgent
    from tamp_rearr.sim.env import Action

    sc = scenario(n, "qnet", seed)
    agent = SelectiveRearrangementAgent(sc)
    hand, arm = ClearTheTable(make_env("hand", sc)), ClearTheTable(make_env("panda", sc))
    pairs = []
    index = 10_000
    while len(pairs) < count:
        index += 1
        want_push = len(pairs) % 2 == 1
        arm.env.reset(index)
        hand.env.reset(index)
        obs = arm.observe()
        nxt = next_object(obs, arm.goal_observation(), agent.grid, agent.segmenter, "accessibility", agent.similarity)
        if nxt.chosen is None:
            continue
        seg = {s.index: s for s in nxt.current_segments}[nxt.chosen]
        action, why = agent.actions.decide(nxt.heightmap, make_heightmap(obs, agent.net_grid), seg, ObjectHistory(),
                                           force="PUSH" if want_push else "GRASP")
        if action is None:
            continue
        a = Action(action.kind, action.x, action.y, action.z, action.theta, ("bin",) if action.kind == "GRASP" else None)
        r_arm, r_hand = arm.execute(a), hand.execute(a)
        # An action the arm cannot plan is a failed one (nothing moved): the hand, with no
        # joint limits or links, may still succeed at it; counted apart as well.
        pairs.append({"kind": a.kind, "arm": bool(r_arm.success), "hand": bool(r_hand.success),
                      "arm_planned": bool(r_arm.executed), "arm_reason": r_arm.reason, "hand_reason": r_hand.reason})
        print(json.dumps({"index": index, **pairs[-1]}), flush=True)
    out = {"actions": len(pairs)}
    for kind in ("GRASP", "PUSH", None):
        rows = [p for p in pairs if kind is None or p["kind"] == kind]
        planned = [p for p in rows if p["arm_planned"]]
        mean = lambda xs: float(np.mean(xs)) if xs else None  # noqa: E731
        out[kind or "all"] = {"compared": len(rows), "same_outcome": mean([p["arm"] == p["hand"] for p in rows]),
                              "same_outcome_planned": mean([p["arm"] == p["hand"] for p in planned]),
                              "arm_success": mean([p["arm"] for p in rows]),
                              "hand_success": mean([p["hand"] for p in rows]),
                              "arm_unplannable": len(rows) - len(planned)}
    out["pairs"] = pairs
    return out


def pct(v):
    return "-" if v is None else f"{100 * v:.1f}"


def num(v, f="{:.2f}"):
    return "-" if v is None else f.format(v)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", choices=["panda", "hand"], default="panda")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--selectors", default="qnet,untrained,heuristic")
    parser.add_argument("--seed", type=int, default=11, help="scenario seed (training scenes use seed 7)")
    parser.add_argument("--first", type=int, default=0, help="first episode index")
    parser.add_argument("--agreement", type=int, default=0, help="compare hand and arm on this many actions instead")
    parser.add_argument("--json", default=None, help="also write the results here")
    parser.add_argument("--records", default=None, help="keep each episode here; a rerun skips those done")
    parser.add_argument("--report", action="store_true", help="print the table from --records only, running nothing")
    parser.add_argument("--weights", default=None, help="Q-network weights for the qnet selector (models/qnet.pt)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    if args.agreement:
        out = agreement(args.agreement, args.sizes[0], args.seed)
        print("\n| primitive | actions | same outcome % | same outcome, arm-planned only % | arm success % | "
              "hand success % | arm could not plan |")
        print("|---|---|---|---|---|---|---|")
        for k in ("GRASP", "PUSH", "all"):
            r = out[k]
            print(f"| {k} | {r['compared']} | {pct(r['same_outcome'])} | {pct(r['same_outcome_planned'])} | "
                  f"{pct(r['arm_success'])} | {pct(r['hand_success'])} | {r['arm_unplannable']} |")
    else:
        if args.report and not args.records:
            parser.error("--report reads --records: name the folder")
        records = Path(args.records) if args.records else None
        weights = Path(args.weights) if args.weights else None
        out = [run_cell(args.robot, s.strip(), n, args.episodes, args.seed, args.first, records, weights, args.report)
               for n in args.sizes for s in args.selectors.split(",")]
        print(f"\n| robot | objects | selector | episodes | grasp success % | pushes / object | actions / object | "
              f"cleared % | lost % | decision ms | s / episode |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in out:
            if not r["episodes"]:
                print(f"| {r['robot']} | {r['objects']} | {r['selector']} | 0 | - | - | - | - | - | - | - |")
                continue
            print(f"| {r['robot']} | {r['objects']} | {r['selector']} | {r['episodes']} | {pct(r['grasp_success'])} | "
                  f"{num(r['pushes_per_object'])} | {num(r['actions_per_object'])} | {pct(r['cleared_fraction'])} | "
                  f"{pct(r['lost_fraction'])} | {num(r['decision_ms'], '{:.0f}')} | {r['wall_s_per_episode']:.0f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
