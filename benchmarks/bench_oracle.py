"""Oracle benchmark: the privileged policy through the real primitives, as an upper bound.

    python benchmarks/bench_oracle.py [--small 20] [--large 10] [--out runs/bench_oracle] [--only small|large]

Runs the oracle on `--small` episodes of 3-7 objects with swaps (scenarios/table2_3to7_swap.yaml)
and `--large` episodes of 16-20 objects in clutter, selective, with swaps
(scenarios/table2_16to20_clutter_selective_swap.yaml), then prints completion, grasp success,
position and rotation error, planning steps, IK and trajectory-optimisation time per solve
(median, p95), the simulation's real-time factor and wall time per episode. Finished
episodes are kept in --out and skipped on a rerun, so an interrupted benchmark resumes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETS = {"small": "table2_3to7_swap", "large": "table2_16to20_clutter_selective_swap"}


def report(name: str, summary: dict) -> list[str]:
    rows = summary["episodes"]
    s = summary["summary"]
    ik = [t for r in rows for kind, t in r["plan_times"] if kind == "ik"]
    tro = [t for r in rows for kind, t in r["plan_times"] if kind == "trajopt"]
    rtf = [r["sim_s"] / r["wall_s"] for r in rows if r["wall_s"] > 0]

    def pct(v, q):
        return f"{np.percentile(v, q) * 1000:.0f}" if v else "-"

    def f(v, scale=1.0, digits=2):
        return "-" if v is None else f"{v * scale:.{digits}f}"

    return [f"| {name} | {s['episodes']} | {f(s['completion'], 100, 1)} | {f(s['grasp_success'], 100, 1)} | "
            f"{f(s['position_error_cm'])} | {f(s['rotation_error_deg'])} | {f(s['planning_steps'], 1, 1)} | "
            f"{pct(ik, 50)} / {pct(ik, 95)} | {pct(tro, 50)} / {pct(tro, 95)} | "
            f"{np.mean(rtf):.2f} | {f(s['wall_s_per_episode'], 1, 0)} |"]


def main(argv=None) -> int:
    from tamp_rearr.config import load_scenario
    from tamp_rearr.eval.runner import run_scenario

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--small", type=int, default=20)
    ap.add_argument("--large", type=int, default=10)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench_oracle"))
    ap.add_argument("--only", choices=list(SETS), default=None)
    args = ap.parse_args(argv)
    lines = ["| episodes of | n | completion % | grasp success % | position error cm | rotation error deg | "
             "planning steps | IK ms (median / p95) | trajopt ms (median / p95) | real-time factor | wall s/episode |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, scenario_name in SETS.items():
        if args.only and key != args.only:
            continue
        count = args.small if key == "small" else args.large
        scenario = load_scenario(ROOT / "scenarios" / f"{scenario_name}.yaml")
        summary = run_scenario(scenario, count, Path(args.out) / scenario_name, "oracle",
                               progress=lambda row: print(f"{scenario_name} episode {row['index']}: "
                                                          f"{'done' if row['completed'] else 'not done'}, "
                                                          f"{row['planning_steps']} actions, {row['wall_s']:.0f} s",
                                                          file=sys.stderr, flush=True))
        lines += report(scenario_name, summary)
    print("\n".join(lines))
    print("\nCompletion is over all episodes; errors and planning steps over completed ones (as in the paper).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
