"""Placer benchmark: held-out episodes (other seed, every object incl. the 6 unseen ones, 1-20
objects), the shipped weights against a raw RGB-D template match.

Prints match success (predicted cell within 5 cm of the grasp point's goal and the right
target / not-in-goal call), position error (cm, targets), yaw error (deg, targets), target
classification, by scene size and for unseen objects, and the per-call time.

    python benchmarks/bench_placer.py --episodes 40
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from tamp_rearr.assets.builtin_objects import builtin_library
from tamp_rearr.policy.placer import FEATURE_STRIDE, NUM_ROTATIONS, load_placer, masked_msd, rotate_crops, rotation_angles
from tamp_rearr.train.placer import (calibrate_threshold, episode_probabilities, load_episodes, match_metrics,
                                     score_samples)
from tamp_rearr.train.placer_data import generate_dataset

SIZES = {"1-5": (1, 5), "6-12": (6, 12), "13-20": (13, 20)}


def raw_scores(ep):
    """Baseline: the masked raw RGB-D template (8 mm) against the goal by mean squared
    difference over the mask, turned into a similarity exp(-msd)."""
    goal = F.avg_pool2d(torch.from_numpy(ep.goal.astype(np.float32))[None], FEATURE_STRIDE)
    crops = torch.from_numpy(ep.crops.astype(np.float32))
    rot = rotate_crops(crops.repeat_interleave(NUM_ROTATIONS, 0),
                       torch.tensor(rotation_angles(), dtype=torch.float32).repeat(len(crops)))
    rot = F.avg_pool2d(rot, FEATURE_STRIDE).view(len(crops), NUM_ROTATIONS, 5, 24, 24)
    m = (rot[:, :, 4:5] > 0.5).float()
    return torch.exp(-masked_msd(goal.expand(len(crops), -1, -1, -1), rot[:, :, :4] * m, m))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--weights", default="models/placer.pt")
    ap.add_argument("--cache", default="runs/placer_data/bench_all")
    ap.add_argument("--val-cache", default="runs/placer_data/train", help="where the baseline's threshold is calibrated")
    ap.add_argument("--out", default="runs/bench_placer.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    placer = load_placer(args.weights)
    card = json.loads(Path(args.weights).with_suffix(".json").read_text())
    unseen = {n for n, m in builtin_library().items() if m.split == "test"}
    eps = load_episodes(generate_dataset(range(args.episodes), Path(args.cache), split="all", seed=300))
    # The baseline's threshold, calibrated like the learned one's: on the training split's validation episodes.
    val_ids = range(card["config"]["val_first"], card["config"]["val_first"] + card["config"]["val_episodes"])
    val = load_episodes([p for p in (Path(args.val_cache) / f"episode_{i:05d}.npz" for i in val_ids) if p.is_file()])
    base_val = [r for ep in val for r in score_samples(raw_scores(ep), ep)]
    base_threshold = calibrate_threshold(np.array([r["best"] for r in base_val]), np.array([r["target"] for r in base_val]))
    results, times = {}, []
    placer.net.eval()
    for name, fn, thr in (("learned", lambda ep: episode_probabilities(placer.net, ep), placer.threshold),
                          ("raw RGB-D", raw_scores, base_threshold)):
        rows = []
        for ep in eps:
            t0 = time.perf_counter()
            prob = fn(ep)
            if name == "learned":
                times.append((time.perf_counter() - t0) / max(len(ep.crops), 1))
            rows += score_samples(prob, ep)
        res = {"all": match_metrics(rows, thr), "threshold": thr,
               "unseen objects": match_metrics([r for r in rows if r["name"] in unseen], thr)}
        for label, (lo, hi) in SIZES.items():
            res[f"{label} objects"] = match_metrics([r for r in rows if lo <= r["n"] <= hi], thr)
        results[name] = res
    print(f"held-out episodes: {len(eps)} (seed 300, all 23 objects, 1-20 per scene); samples: {results['learned']['all']['samples']}")
    print(f"{'model':10s} {'subset':15s} {'samples':>7s} {'match %':>8s} {'pos cm':>7s} {'yaw deg':>8s} {'class %':>8s}")
    for name, res in results.items():
        for subset, m in res.items():
            if subset == "threshold" or m is None:
                continue
            print(f"{name:10s} {subset:15s} {m['samples']:7d} {100 * m['match_success']:8.2f} "
                  f"{m['position_error_cm'] if m['position_error_cm'] is not None else float('nan'):7.2f} "
                  f"{m['yaw_error_deg'] if m['yaw_error_deg'] is not None else float('nan'):8.1f} "
                  f"{100 * m['target_classification']:8.2f}")
    # One decision as the agent makes it: a single crop against the goal, maps and occupancy included.
    ep = eps[0]
    occupancy = np.zeros(ep.goal.shape[1:], bool)
    goal = ep.goal.astype(np.float32)
    from tamp_rearr.perception.heightmap import HeightmapGrid
    from tamp_rearr.policy.nets import NET_RESOLUTION

    grid = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), NET_RESOLUTION)
    placer.decide(ep.crops[0].astype(np.float32), goal, occupancy, grid)
    t0 = time.perf_counter()
    for i in range(10):
        placer.decide(ep.crops[i % len(ep.crops)].astype(np.float32), goal, occupancy, grid)
    single = (time.perf_counter() - t0) / 10
    print(f"learned placer: {1000 * single:.0f} ms per decision (Placer.decide, one crop, 1 thread); "
          f"{1000 * np.mean(times):.1f} ms per crop batched per episode; "
          f"thresholds: learned {placer.threshold:.3f}, raw {base_threshold:.3f}")
    print("paper anchors: 93.33 % match success, 2.04 cm, 98.58 % target classification")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
