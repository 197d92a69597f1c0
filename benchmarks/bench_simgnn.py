"""SimGNN benchmark on held-out episodes (seeds never used in training).

    python benchmarks/bench_simgnn.py [--episodes 20] [--sizes 5 10 20] [--weights FILE]

For sampled episode states of 5, 10 and 20 objects (tamp_rearr/train/simgnn_data.py), on
the pairs Algorithm 2 scores, prints: the mean squared error of SimGNN's similarity against
the exact one (the paper's anchor: below 1.18e-3); how often Algorithm 2 with SimGNN picks
an object that exact GED also ranks best; and the time per pair and per decision of
SimGNN (batched), of the exact identity GED and of networkx's A* (stopped after 10 s; pairs
that hit the limit are counted).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

SEED0 = 50_000


def main(argv=None) -> int:
    from tamp_rearr.graphs.ged import astar_ged, identity_ged, similarity_from_ged
    from tamp_rearr.graphs.scene_graph import ROBOT
    from tamp_rearr.graphs.sequencing import make_similarity
    from tamp_rearr.train.simgnn_data import episode_states, sampler_for

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--astar-pairs", type=int, default=6, help="A* pairs timed per size (it is slow)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20], help="objects per scene")
    ap.add_argument("--weights", default=None, help="SimGNN weights to score (default: the shipped models/simgnn.pt)")
    args = ap.parse_args(argv)
    from tamp_rearr.errors import EpisodeError

    if args.weights:
        from pathlib import Path

        from tamp_rearr.graphs.simgnn import load_simgnn

        simgnn = load_simgnn(Path(args.weights))
    else:
        simgnn = make_similarity("simgnn")
    rows = []
    skipped = {}
    for size in args.sizes:
        # No goal may cover a starting place up to 13 objects; past that the goals do not fit
        # clear of the starting footprints, so they are drawn over them (swap "any", as in
        # scenarios/table3_20objects.yaml).
        sampler = sampler_for(size, size, swap=False if size < 14 else "any")
        errors, agree, decisions = [], 0, 0
        t_sim, t_fast, t_astar, astar_timeouts, n_pairs = [], [], [], 0, 0
        t_dec_sim, t_dec_fast = [], []
        for e in range(args.episodes):
            rng = np.random.default_rng([SEED0, size, e])
            try:
                states = list(episode_states(sampler, rng, states=2))
            except EpisodeError:
                skipped[size] = skipped.get(size, 0) + 1  # no layout within the sampler's budget
                continue
            for current, goal, _ in states:
                cands = [n for n, d in current.nodes(data=True) if n != ROBOT and not d.get("at_goal")]
                if not cands:
                    continue
                subs = []
                for v in cands:
                    sub = current.copy()
                    sub.remove_node(v)
                    subs.append(sub)
                t = time.perf_counter()
                exact = np.array([similarity_from_ged(identity_ged(s, goal), len(s), len(goal)) for s in subs])
                t_dec_fast.append(time.perf_counter() - t)
                t = time.perf_counter()
                pred = simgnn.many([(s, goal) for s in subs])
                t_dec_sim.append(time.perf_counter() - t)
                t_sim.append(t_dec_sim[-1] / len(subs))
                t_fast.append(t_dec_fast[-1] / len(subs))
                errors.extend((pred - exact) ** 2)
                n_pairs += len(subs)
                decisions += 1
                agree += bool(exact[int(np.argmax(pred))] >= exact.max() - 1e-9)
                if len(t_astar) + astar_timeouts < args.astar_pairs:
                    t = time.perf_counter()
                    astar_ged(subs[0], goal, timeout=10.0)
                    elapsed = time.perf_counter() - t
                    if elapsed >= 9.9:
                        astar_timeouts += 1
                    else:
                        t_astar.append(elapsed)
        astar = f"{1000 * np.median(t_astar):.1f}" if t_astar else "-"
        ratio = f"{np.median(t_astar) / np.median(t_sim):.0f}x" if t_astar else "-"
        rows.append(f"| {size} | {n_pairs} | {np.mean(errors):.2e} | {100 * agree / max(decisions, 1):.1f} ({decisions}) | "
                    f"{1000 * np.median(t_sim):.3f} | {1000 * np.median(t_fast):.3f} | {astar} ({astar_timeouts} timed out) | "
                    f"{ratio} | {1000 * np.median(t_dec_sim):.2f} | {1000 * np.median(t_dec_fast):.2f} |")
        print(f"size {size} done", file=sys.stderr, flush=True)
    print("| objects | pairs | MSE | Algorithm 2 agrees with exact % (decisions) | SimGNN ms/pair | identity GED ms/pair | "
          "A* ms/pair | A* / SimGNN | SimGNN ms/decision | identity ms/decision |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    if skipped:
        print(f"episodes skipped (no layout within the sampler's attempts): {skipped}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
