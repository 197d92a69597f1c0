"""Goal matching on the benchmark's own scenarios: how often is an object judged wrongly?

    python benchmarks/bench_matching.py [--episodes 20] [--scenarios table2_3to7 ...]

For each scenario file (default: the six Table 2 settings and table3_10objects), the first
image of episodes 0..N-1 (the benchmark's episodes) is segmented with the oracle segmenter
and matched to the goal image; each object is judged right when it gets its own goal object
(a target) or none (a non-target). Two rules side by side: the cost limit alone ("strict")
and with distinctive pairs kept (perception/matching.py, the default). Prints a markdown
table and each object judged wrongly by the default rule.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

SCENARIOS = ["table2_3to7", "table2_3to7_swap", "table2_3to7_selective", "table2_3to7_selective_swap",
             "table2_16to20_clutter_selective", "table2_16to20_clutter_selective_swap", "table3_10objects"]
ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import tamp_rearr.perception.matching as matching
    from tamp_rearr.config import load_scenario
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
    from tamp_rearr.perception.segmentation import OracleSegmenter
    from tamp_rearr.sim.episode import EpisodeGenerator

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    args = ap.parse_args(argv)
    segmenter = OracleSegmenter()
    rules = {"strict": -1.0, "default": matching.DISTINCT_COST}  # a negative limit keeps no pair
    rows, wrong = [], []
    for name in args.scenarios:
        gen = EpisodeGenerator(load_scenario(ROOT / "scenarios" / f"{name}.yaml"))
        grid = HeightmapGrid.for_world(gen.scenario.world)
        counts = {rule: [0, 0, 0] for rule in rules}  # right, judged, non-targets taken for targets
        for i in range(args.episodes):
            ep = gen.generate(i)
            current = segmenter.segment(make_heightmap(ep.initial, grid))
            goal = segmenter.segment(make_heightmap(ep.goal, grid))
            label = {gen.world.objects[n].label: n for n in ep.spec.objects}
            goal_name = {g.index: label[g.label] for g in goal}
            for rule, limit in rules.items():
                matching.DISTINCT_COST = limit
                try:
                    m = matching.match_to_goal(current, goal)
                finally:
                    matching.DISTINCT_COST = rules["default"]
                for s in current:
                    truth = label[s.label] if label[s.label] in ep.spec.targets else None
                    got = goal_name.get(m.goal_of[s.index])
                    counts[rule][0] += got == truth
                    counts[rule][1] += 1
                    counts[rule][2] += got is not None and truth is None
                    if got != truth and rule == "default":
                        wrong.append(f"{name} episode {i}: {label[s.label]} judged {got or 'not in the goal'}")
        rows.append((name, counts))
        print(f"{name} done", file=sys.stderr, flush=True)
    print(f"## Goal matching, first image of episodes 0-{args.episodes - 1} (oracle segments)\n")
    print("| scenario | objects judged | wrong, cost limit alone | wrong, default | non-targets taken for targets (default) |")
    print("|---|---|---|---|---|")
    for name, c in rows:
        print(f"| {name} | {c['default'][1]} | {c['strict'][1] - c['strict'][0]} | {c['default'][1] - c['default'][0]} | "
              f"{c['default'][2]} |")
    if wrong:
        print("\nJudged wrongly by the default rule:\n")
        print("\n".join(f"- {w}" for w in wrong))
    return 0


if __name__ == "__main__":
    sys.exit(main())
