"""Perception and sequencing benchmark: segmentation, goal matching, graphs, GED.

    python benchmarks/bench_perception.py [--scenes 10]

Prints, on generated scenes (episode indices from 2000, away from the tests):
1. the `depth` segmenter against the `oracle` one (label image): mean IoU of matched
   instances and the fraction of objects found (IoU >= 0.5), for 5, 10 and 20 objects;
2. target classification accuracy of goal matching (each current object labelled with
   its goal object or "not in the goal"), on selective episodes of unseen (test-split)
   objects and on episodes of 5, 10 and 20 objects of all objects;
3. time per step of scene-graph construction and of Algorithm 2, for 5, 10 and 20 objects;
4. A* against the fast identity path for the graph edit distances Algorithm 2 computes, on
   the same pairs (two per scene; A* stopped after 5 s per pair; timeouts are counted).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

SIZES = {5: dict(initial_objects=[5, 5], goal_objects=[2, 4], selective=True, clutter=False),
         10: dict(initial_objects=[10, 10], goal_objects=[3, 7], selective=True, clutter=True),
         20: dict(initial_objects=[20, 20], goal_objects=[5, 10], selective=True, clutter=True)}


def classification_accuracy(ep, gen, segments, goal_segments, goal_of) -> tuple[int, int]:
    """Correct / total over current segments, judged against the simulator's labels."""
    name = {gen.world.objects[n].label: n for n in ep.spec.objects}
    goal_name = {g.index: name.get(g.label) for g in goal_segments}
    ok = 0
    for s in segments:
        truth = name.get(s.label)
        g = goal_of.get(s.index)
        if truth in ep.spec.targets:
            ok += g is not None and goal_name.get(g) == truth
        else:
            ok += g is None
    return ok, len(segments)


def main(argv=None) -> int:
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.graphs.ged import astar_ged, identity_ged
    from tamp_rearr.graphs.scene_graph import ROBOT, build_graph
    from tamp_rearr.graphs.sequencing import sequence
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
    from tamp_rearr.perception.matching import match_to_goal
    from tamp_rearr.perception.segmentation import DepthSegmenter, OracleSegmenter, match_instances
    from tamp_rearr.sim.episode import EpisodeGenerator

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=10)
    args = ap.parse_args(argv)
    oracle, depth = OracleSegmenter(), DepthSegmenter()
    seg_rows, cls_rows, graph_rows, ged_rows = [], [], [], []

    def run_size(label, settings, objects=None):
        cfg = {"name": f"bench_{label}", "episode": {"swap": False, **settings}}
        if objects:
            cfg["objects"] = objects
        gen = EpisodeGenerator(scenario_from_dict(cfg))
        grid = HeightmapGrid.for_world(gen.scenario.world)
        stats = {k: [] for k in ("miou", "recall", "cls_ok", "cls_n", "graph_s", "seq_s", "astar", "fast",
                                 "timeouts", "agree")}
        for i in range(2000, 2000 + args.scenes):
            ep = gen.generate(i)
            hm, goal_hm = make_heightmap(ep.initial, grid), make_heightmap(ep.goal, grid)
            truth, goal_truth = oracle.segment(hm), oracle.segment(goal_hm)
            m_iou, recall, _ = match_instances(depth.segment(hm), truth)
            stats["miou"].append(m_iou)
            stats["recall"].append(recall)
            matching = match_to_goal(truth, goal_truth)
            ok, n = classification_accuracy(ep, gen, truth, goal_truth, matching.goal_of)
            stats["cls_ok"].append(ok)
            stats["cls_n"].append(n)
            t = time.perf_counter()
            current = build_graph("accessibility", hm, truth, matching.goal_of)
            goal = build_graph("accessibility", goal_hm, goal_truth)
            stats["graph_s"].append((time.perf_counter() - t) / 2)
            t = time.perf_counter()
            sequence(current, goal)
            stats["seq_s"].append(time.perf_counter() - t)
            # The pairs Algorithm 2 scores, timed both ways.
            for v in [n for n in current if n != ROBOT][:2]:
                sub = current.copy()
                sub.remove_node(v)
                t = time.perf_counter()
                fast = identity_ged(sub, goal)
                stats["fast"].append(time.perf_counter() - t)
                t = time.perf_counter()
                try:
                    exact = astar_ged(sub, goal, timeout=5.0)
                except Exception:  # networkx may give up without a value
                    exact = None
                elapsed = time.perf_counter() - t
                if elapsed >= 4.95:
                    stats["timeouts"].append(1)
                else:
                    stats["astar"].append(elapsed)
                    stats["agree"].append(exact is not None and abs(exact - fast) < 1e-9)
        return stats

    for n, settings in SIZES.items():
        s = run_size(str(n), settings)
        seg_rows.append(f"| {n} | {np.mean(s['miou']):.3f} | {np.mean(s['recall']):.3f} |")
        cls_rows.append(f"| {n} objects, all objects | {sum(s['cls_n'])} | {100 * sum(s['cls_ok']) / sum(s['cls_n']):.2f} |")
        graph_rows.append(f"| {n} | {1000 * np.mean(s['graph_s']):.1f} | {1000 * np.mean(s['seq_s']):.1f} |")
        astar_ms = f"{1000 * np.median(s['astar']):.1f}" if s["astar"] else "-"
        ratio = f"{np.median(s['astar']) / np.median(s['fast']):.0f}x" if s["astar"] else "-"
        ged_rows.append(f"| {n} | {len(s['astar']) + len(s['timeouts'])} | {astar_ms} | {1000 * np.median(s['fast']):.3f} | "
                        f"{ratio} | {len(s['timeouts'])} | {all(s['agree'])} |")
        print(f"size {n} done", file=sys.stderr, flush=True)
    unseen = run_size("unseen", dict(initial_objects=[3, 6], goal_objects=[1, 5], selective=True, clutter=False),
                      objects={"split": "test"})
    cls_rows.insert(0, f"| 3-6 unseen (test split) objects | {sum(unseen['cls_n'])} | "
                       f"{100 * sum(unseen['cls_ok']) / sum(unseen['cls_n']):.2f} |")

    print(f"## Segmentation: depth against oracle ({args.scenes} scenes each)\n")
    print("| objects | mean IoU | objects found (IoU >= 0.5) |\n|---|---|---|")
    print("\n".join(seg_rows))
    print("\n## Target classification (oracle segments, goal matching)\n")
    print("| episodes | objects judged | accuracy % |\n|---|---|---|")
    print("\n".join(cls_rows))
    print("\n## Time per step\n")
    print("| objects | accessibility graph ms | Algorithm 2 ms |\n|---|---|---|")
    print("\n".join(graph_rows))
    print("\n## Graph edit distance: A* against the identity fast path (same pairs)\n")
    print("| objects | pairs | A* ms (median, finished) | fast ms (median) | ratio | A* timeouts (5 s) | agree |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(ged_rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
