"""Episode generation benchmark: speed, rejection rate and clutter per setting.

    python benchmarks/bench_generation.py --episodes 5 [--json out.json]

Prints (1) episodes generated per minute for 5, 10 and 20 objects, with the fraction of
sampled layouts that were rejected and why; (2) the clutter coefficient c(P) of the initial
and goal scenes for each Table 2 scenario (mean and range). Episode indices start at 1000,
away from the ones the tests use.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ["table2_3to7", "table2_3to7_swap", "table2_3to7_selective", "table2_3to7_selective_swap",
          "table2_16to20_clutter_selective", "table2_16to20_clutter_selective_swap"]
SIZES = {  # objects -> episode settings
    5: dict(initial_objects=[5, 5], goal_objects=[5, 5], clutter=False),
    10: dict(initial_objects=[10, 10], goal_objects=[5, 5], selective=True, clutter=True),
    20: dict(initial_objects=[20, 20], goal_objects=[5, 8], selective=True, clutter=True),
}


def run(generator, episodes: int, first: int = 1000):
    from tamp_rearr.errors import EpisodeError

    specs, seconds = [], []
    for i in range(first, first + episodes):
        t = time.perf_counter()
        try:
            specs.append(generator.generate(i).spec)
        except EpisodeError as exc:  # reported, not fatal: the table says how many failed
            print(f"episode {i}: {exc}", file=sys.stderr)
        seconds.append(time.perf_counter() - t)
    return specs, seconds


def rejection_summary(specs):
    rejected = sum(s.attempts - 1 for s in specs)
    total = sum(s.attempts for s in specs)
    reasons = Counter()
    for s in specs:
        reasons.update(s.rejections)
    return rejected / total, dict(reasons.most_common())


def main(argv=None) -> int:
    from tamp_rearr.config import load_scenario, scenario_from_dict
    from tamp_rearr.sim.episode import EpisodeGenerator

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=5, help="episodes per size and per setting")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), choices=list(SIZES),
                    help="object counts for the speed table")
    args = ap.parse_args(argv)
    report = {"episodes": args.episodes, "sizes": {}, "table2": {}}

    print(f"## Generation speed ({args.episodes} episodes each, one world per setting)\n")
    print("| objects | setting | s/episode (median) | episodes/min | world build s | rejected samples | top reasons |")
    print("|---|---|---|---|---|---|---|")
    for n, settings in SIZES.items():
        if n not in args.sizes:
            continue
        t = time.perf_counter()
        gen = EpisodeGenerator(scenario_from_dict({"name": f"bench{n}", "episode": {"swap": False, **settings}}))
        build = time.perf_counter() - t
        specs, secs = run(gen, args.episodes)
        frac, reasons = rejection_summary(specs)
        per_min = 60.0 * len(specs) / sum(secs)
        label = ("cluttered" if settings.get("clutter") else "spread") + (", selective" if settings.get("selective") else "")
        top = "; ".join(f"{k}: {v}" for k, v in list(reasons.items())[:3]) or "-"
        failed = len(secs) - len(specs)
        print(f"| {n} | {label} | {np.median(secs):.2f} | {per_min:.1f} | {build:.1f} | {frac:.1%} | {top} |"
              + (f" ({failed} of {len(secs)} episodes found no valid layout)" if failed else ""))
        report["sizes"][n] = {"median_s": float(np.median(secs)), "per_min": per_min, "build_s": build,
                              "rejected_fraction": frac, "reasons": reasons}
        sys.stdout.flush()

    print(f"\n## Clutter coefficient c(P) per Table 2 setting ({args.episodes} episodes each; cluttered: c >= 1.0)\n")
    print("| scenario | objects | targets | covered goals | c initial mean [min, max] | c goal mean [min, max] |")
    print("|---|---|---|---|---|---|")
    for name in TABLE2:
        gen = EpisodeGenerator(load_scenario(ROOT / "scenarios" / f"{name}.yaml"))
        specs, _ = run(gen, args.episodes)
        ci = np.array([s.clutter_initial for s in specs])
        cg = np.array([s.clutter_goal for s in specs if s.clutter_goal is not None])
        objs = [len(s.objects) for s in specs]
        tgts = [len(s.targets) for s in specs]
        swaps = [len(s.swaps) for s in specs]
        goal_txt = f"{cg.mean():.2f} [{cg.min():.2f}, {cg.max():.2f}]" if len(cg) else "- (one target)"
        print(f"| {name} | {min(objs)}-{max(objs)} | {min(tgts)}-{max(tgts)} | {min(swaps)}-{max(swaps)} | "
              f"{ci.mean():.2f} [{ci.min():.2f}, {ci.max():.2f}] | {goal_txt} |")
        report["table2"][name] = {"clutter_initial": ci.tolist(), "clutter_goal": cg.tolist(),
                                  "objects": objs, "targets": tgts, "covered_goals": swaps}
        sys.stdout.flush()
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
