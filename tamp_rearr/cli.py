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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tamp-rearr", description="Selective object rearrangement in clutter.")
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="generate a scenario's episodes (goal and initial images, ground truth)")
    gen.add_argument("scenario", help="scenario YAML file")
    gen.add_argument("--episodes", type=int, default=None, help="number of episodes (default: the scenario's)")
    gen.add_argument("--out", default=None, help="output folder (default: the scenario's output_dir)")
    gen.set_defaults(func=_generate)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except TampRearrError as exc:
        print(f"tamp-rearr: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tamp-rearr: interrupted; finished episodes are kept and a rerun resumes after them",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
