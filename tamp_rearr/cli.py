"""The `tamp-rearr` command: parse, call, print."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tamp_rearr.errors import TampRearrError


def _generate(args) -> int:
    from tqdm import tqdm

    from tamp_rearr.config import load_scenario
    from tamp_rearr.sim.episode import EpisodeGenerator, save_episode

    scenario = load_scenario(args.scenario)
    count = args.episodes if args.episodes is not None else scenario.episodes
    out = Path(args.out) if args.out else Path(scenario.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    generator = None
    written, skipped = [], 0
    start = time.perf_counter()
    for index in tqdm(range(count), desc=f"generating {scenario.name}", unit="episode", file=sys.stderr):
        folder = out / f"episode_{index:04d}"
        if (folder / "spec.json").is_file():  # finished earlier: resume past it
            skipped += 1
            continue
        if generator is None:
            generator = EpisodeGenerator(scenario)
        episode = generator.generate(index)
        save_episode(episode, folder)
        s = episode.spec
        written.append(s)
        tqdm.write(f"episode {index}: {len(s.objects)} objects, {len(s.targets)} targets, "
                   f"{len(s.swaps)} covered goals, clutter c={s.clutter_initial:.2f}, "
                   f"{s.attempts} attempt(s) -> {folder / 'preview.png'}", file=sys.stderr)
    elapsed = time.perf_counter() - start
    summary = {"scenario": scenario.name, "episodes_written": len(written), "episodes_skipped": skipped,
               "seconds": round(elapsed, 2), "out": str(out)}
    (out / "generate_summary.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {len(written)} episode(s) to {out} in {elapsed:.1f} s"
          + (f" ({skipped} already there, skipped)" if skipped else ""))
    return 0


def _run(args) -> int:
    from tqdm import tqdm

    from tamp_rearr.config import load_scenario
    from tamp_rearr.eval.runner import run_scenario

    scenario = load_scenario(args.scenario)
    count = args.episodes if args.episodes is not None else scenario.episodes
    out = Path(args.out) if args.out else Path(scenario.output_dir)
    meshcat = None
    if args.meshcat:
        from tamp_rearr.viz.meshcat_server import start_meshcat

        meshcat = start_meshcat()
        print(f"Meshcat is at {meshcat.web_url()}", flush=True)
    bar = tqdm(total=count, desc=f"{args.policy or scenario.policy} on {scenario.name}", unit="episode",
               file=sys.stderr)

    def progress(row):
        bar.update(1)
        tqdm.write(f"episode {row['index']}: {'completed' if row['completed'] else 'not completed'}, "
                   f"{row['planning_steps']} actions, position error "
                   f"{_fmt(row['position_error_cm'])} cm, rotation error {_fmt(row['rotation_error_deg'])} deg, "
                   f"grasps {row['grasp_successes']}/{row['grasps']}, {row['wall_s']:.0f} s"
                   + (f", ERROR {row['error'].splitlines()[-1]}" if row.get("error") else ""), file=sys.stderr)

    try:
        summary = run_scenario(scenario, count, out, args.policy, meshcat, progress, record=args.record)
    finally:
        bar.close()
    s = summary["summary"]
    print(f"{scenario.name} ({summary['policy']}): {s['episodes']} episode(s); completion "
          f"{_fmt(100 * s['completion'] if s['completion'] is not None else None)} %; position error "
          f"{_fmt(s['position_error_cm'])} cm, rotation error {_fmt(s['rotation_error_deg'])} deg, "
          f"planning steps {_fmt(s['planning_steps'])} (completed episodes); grasp success "
          f"{_fmt(100 * s['grasp_success'] if s['grasp_success'] is not None else None)} %")
    print(f"results: {out / 'results.json'}")
    return 0


def _from_step(args) -> int:
    from tamp_rearr.eval.runner import from_step_folder, run_from_step

    meshcat = None
    if args.meshcat:
        from tamp_rearr.viz.meshcat_server import start_meshcat

        meshcat = start_meshcat()
        print(f"Meshcat is at {meshcat.web_url()}", flush=True)
    row = run_from_step(Path(args.episode), args.step, Path(args.out) if args.out else None, args.policy,
                        meshcat, record=args.record)
    out = Path(args.out) if args.out else from_step_folder(Path(args.episode), args.step)
    memory = "" if row["policy"] != "agent" else \
        ", with its logged memory" if row.get("memory_restored") else ", with a fresh memory"
    print(f"from step {args.step} of {args.episode} ({row['policy']}{memory}): "
          f"{'completed' if row['completed'] else 'not completed'}, {row['planning_steps']} actions in all, "
          f"position error {_fmt(row['position_error_cm'])} cm; stopped: {row['stop_reason']}"
          + (f"; ERROR {row['error'].splitlines()[-1]}" if row.get("error") else ""))
    print(f"episode: {out}")
    return 0


def _train(args) -> int:
    log = lambda line: print(line, flush=True)  # noqa: E731
    if args.model == "simgnn":
        from tamp_rearr.train.simgnn import TrainConfig, train

        cfg = TrainConfig(train_episodes=args.episodes or 240, val_episodes=args.val_episodes or 40,
                          epochs=args.epochs, out=args.out or "models/simgnn.pt",
                          **({"lr": args.lr} if args.lr is not None else {}))
        train(cfg, log=log)
        return 0
    if args.model == "placer":
        from tamp_rearr.train.placer import PlacerTrainConfig, train_placer

        cfg = PlacerTrainConfig(train_episodes=args.episodes or 600, val_episodes=args.val_episodes or 80,
                                steps=args.steps, loss=args.loss, out=args.out or "models/placer.pt",
                                generate=not args.cached_only)
        train_placer(cfg, log=log)
        return 0
    if args.model == "qnet":
        from tamp_rearr.train.qnet import QTrainConfig, train_qnet

        cfg = QTrainConfig(iterations=args.iterations, out_dir=args.run_dir or "runs/qnet",
                           models_dir=str(Path(args.out).parent) if args.out else "models")
        train_qnet(cfg, log=log)
        return 0
    print(f"tamp-rearr: error: unknown model {args.model!r}; available: simgnn, placer, qnet", file=sys.stderr)
    return 2


def _bench(args) -> int:
    from tamp_rearr.eval.bench import cells_for, run_bench

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    tables = [t.strip() for t in args.tables.split(",") if t.strip()]
    cells = cells_for(tables, policies, args.only)
    if not cells:
        print("tamp-rearr: error: no benchmark cell matches --tables/--policies/--only", file=sys.stderr)
        return 2
    report = run_bench(cells, args.seeds, args.episodes, Path(args.out), workers=args.workers,
                       ray_address=args.ray_address, report_only=args.report)
    print((Path(args.out) / "bench.md").read_text())
    print(f"bench: {Path(args.out) / 'bench.json'} ({len(report['cells'])} cells)")
    return 0


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tamp-rearr", description="Selective object rearrangement in clutter.")
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="generate a scenario's episodes (goal and initial images, ground truth)")
    gen.add_argument("scenario", help="scenario YAML file")
    gen.add_argument("--episodes", type=int, default=None, help="number of episodes (default: the scenario's)")
    gen.add_argument("--out", default=None, help="output folder (default: the scenario's output_dir)")
    gen.set_defaults(func=_generate)
    run = sub.add_parser("run", help="run a scenario's episodes with a policy and report the metrics")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--episodes", type=int, default=None, help="number of episodes (default: the scenario's)")
    run.add_argument("--out", default=None, help="output folder (default: the scenario's output_dir)")
    run.add_argument("--policy", choices=["oracle", "agent"], default=None, help="override the scenario's policy")
    run.add_argument("--meshcat", action="store_true", help="serve Drake's Meshcat on localhost and animate the run")
    run.add_argument("--record", action="store_true",
                     help="save each episode as a self-contained Meshcat replay (episode_NNNN/replay.html)")
    run.set_defaults(func=_run)
    fs = sub.add_parser("from-step", help="rebuild a logged episode just before one of its steps and let a "
                                          "policy go on from there")
    fs.add_argument("episode", help="an episode folder (episode_NNNN, from run or bench)")
    fs.add_argument("step", type=int, help="the step to go on from: the scene is as it was before it")
    fs.add_argument("--out", default=None, help="output folder (default EPISODE/from_step_NNNN)")
    fs.add_argument("--policy", choices=["oracle", "agent"], default=None,
                    help="the policy that goes on (default: the one that ran the episode)")
    fs.add_argument("--meshcat", action="store_true", help="serve Drake's Meshcat on localhost and animate it")
    fs.add_argument("--record", action="store_true", help="save it as a self-contained Meshcat replay")
    fs.set_defaults(func=_from_step)
    tr = sub.add_parser("train", help="train a learned module (simgnn, placer, qnet)")
    tr.add_argument("model", help="which module: simgnn, placer or qnet")
    tr.add_argument("--episodes", type=int, default=None,
                    help="training episodes (default: 240 for simgnn, 600 for placer)")
    tr.add_argument("--val-episodes", type=int, default=None, help="held-out validation episodes (default 40 / 80)")
    tr.add_argument("--epochs", type=int, default=25, help="simgnn: passes over the data")
    tr.add_argument("--steps", type=int, default=3000, help="placer: optimisation steps")
    tr.add_argument("--lr", type=float, default=None, help="simgnn: peak learning rate (default 3e-3, falling along a cosine)")
    tr.add_argument("--loss", choices=["bce", "softmax"], default="bce", help="placer: loss")
    tr.add_argument("--cached-only", action="store_true",
                    help="placer: train on the episodes already generated (another process makes the rest) and "
                         "add new ones at every evaluation")
    tr.add_argument("--iterations", type=int, default=2000,
                    help="qnet: actions to train on in total (a rerun resumes from the checkpoint)")
    tr.add_argument("--run-dir", default=None,
                    help="qnet: checkpoints and replay memory (default runs/qnet; a rerun resumes there)")
    tr.add_argument("--out", default=None, help="weights file (default models/NAME.pt; the model card beside it)")
    tr.set_defaults(func=_train)
    b = sub.add_parser("bench", help="run the Table 2 settings and the Table 3 ablation (parallel, resumable)")
    b.add_argument("--tables", default="table2,table3", help="comma-separated: table2, table3")
    b.add_argument("--policies", default="agent", help="comma-separated: agent, oracle")
    b.add_argument("--only", nargs="*", default=None, help="keep cells whose name contains any of these")
    b.add_argument("--seeds", type=int, default=3, help="seeds per cell (paper: 3)")
    b.add_argument("--episodes", type=int, default=20, help="episodes per seed (paper: 100)")
    b.add_argument("--workers", type=int, default=2, help="worker processes on this machine")
    b.add_argument("--ray-address", default=None, help="run the episodes as Ray tasks on this cluster")
    b.add_argument("--out", default="runs/bench", help="benchmark folder (a rerun resumes in it)")
    b.add_argument("--report", action="store_true",
                   help="run nothing: write and print the tables from the episodes finished in --out")
    b.set_defaults(func=_bench)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except TampRearrError as exc:
        print(f"tamp-rearr: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tamp-rearr: interrupted; finished episodes and the steps taken so far are written, "
              "and a rerun resumes after the finished ones",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
