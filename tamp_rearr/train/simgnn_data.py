"""Training pairs for SimGNN: exactly the pairs Algorithm 2 scores, from generated episodes.

For an episode layout (sampled by the scenario's rules, geometry only) we replay a few states
of its life (more for smaller scenes, `STATES`): some non-targets already in the bin, some
targets already at their goals.
Each object's footprint is drawn into a heightmap grid as its mask (no rendering: masks are
what the oracle segmenter would give for unoccluded objects), the accessibility graphs of
the state and of the goal are built exactly as at run time, and every candidate vertex v
gives a pair (G_t - v, G_goal) labelled y = exp(-GED / mean size) with exact GED (the
identity path, exact for our labels). A fraction of pairs get a few random edge flips
(coverage beyond what layouts produce). Seeds cycle through the sizes and, per size, through
the swap rules (`SWAPS`). Generation is cached per episode seed: a rerun reuses what exists.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np

from tamp_rearr.graphs.ged import identity_ged, similarity_from_ged
from tamp_rearr.graphs.scene_graph import ROBOT, accessibility_graph
from tamp_rearr.graphs.simgnn import node_features
from tamp_rearr.perception.heightmap import Heightmap, HeightmapGrid
from tamp_rearr.perception.segmentation import describe
from tamp_rearr.sim.footprint import place

SIZES = ((3, 7), (8, 13), (14, 20))  # initial object counts, mixed in training
# How goals may relate to starting places, cycled over the seeds of each size: none covered,
# at least one swap, or drawn without regard to them. The last is how 20-object scenes are
# made (scenarios/table3_20objects.yaml: ten goals clear of twenty footprints do not fit),
# and the model trained without it was 22x the paper's error there: its largest scenes had at
# most two covered goals, the benchmark's have many.
SWAPS = (False, True, "any")
# States replayed per episode, by size class of SIZES. A state of a small scene gives few pairs
# (one per candidate vertex), and with four states each the 3-7-object class was 14 % of the
# pairs: trained on its pairs alone at a learning rate of 1e-2, SimGNN overfitted them (training
# MSE 1.7e-3, validation 3.4e-3); with sixteen states (4x the pairs) both fell to 2.2e-3 (session 19).
STATES = (16, 8, 4)
# In the names of the pair cache and the checkpoint (train/simgnn.py): pairs made by other rules
# are not mixed in.
DATA_VERSION = 3


def swap_mode(seed: int, sizes=SIZES):
    return SWAPS[(seed // len(sizes)) % len(SWAPS)]


def _segments(names, poses, models, grid):
    import cv2

    h, w = grid.shape
    height = np.zeros((h, w), np.float32)
    masks = []
    for name in names:
        p = poses[name]
        poly = place(models[name].footprint, p.x, p.y, p.yaw)
        rows, cols = grid.to_cell(poly[:, 0], poly[:, 1])
        m = np.zeros((h, w), np.uint8)
        cv2.fillConvexPoly(m, np.stack([cols, rows], axis=1).astype(np.int32), 1)
        masks.append(m.astype(bool))
        height[masks[-1]] = models[name].height
    hm = Heightmap(grid, np.full((h, w, 3), 128, np.uint8), height, np.zeros((h, w), np.int32))
    return hm, [describe(i, m, hm) for i, m in enumerate(masks) if m.any()]


def episode_states(sampler, rng: np.random.Generator, states: int = 4):
    """(current graph, goal graph) for a few states of one sampled episode's life."""
    names, targets, initial, goals = sampler.sample(rng)
    grid = HeightmapGrid.for_world(sampler.scenario.world)
    goal_index = {t: k for k, t in enumerate(sorted(targets))}
    goal_hm, goal_segs = _segments(sorted(targets), goals, sampler.models, grid)
    goal_graph = accessibility_graph(goal_hm, goal_segs, None)
    non_targets = [n for n in names if n not in targets]
    for _ in range(states):
        gone = [n for n in non_targets if rng.uniform() < rng.uniform(0, 0.8)]
        home = [t for t in targets if rng.uniform() < rng.uniform(0, 0.6)]
        present = [n for n in names if n not in gone]
        poses = {n: (goals[n] if n in home else initial[n]) for n in present}
        hm, segs = _segments(present, poses, sampler.models, grid)
        goal_of = {i: (goal_index[n] if n in targets else None) for i, n in enumerate(present)}
        at_goal = {i for i, n in enumerate(present) if n in home}
        yield accessibility_graph(hm, segs, goal_of, at_goal), goal_graph, len(names)


def episode_pairs(sampler, seed: int, rng: np.random.Generator, states: int = 4, perturb: float = 0.3):
    """Pairs (x1, a1, x2, a2, y, n_objects) from one sampled episode."""
    out = []
    for current, goal_graph, n_objects in episode_states(sampler, rng, states):
        for v in [n for n, d in current.nodes(data=True) if n != ROBOT and not d.get("at_goal")]:
            sub = current.copy()
            sub.remove_node(v)
            if rng.uniform() < perturb and len(sub) >= 2:
                nodes = list(sub.nodes())
                for _ in range(int(rng.integers(1, 4))):
                    a, b = rng.choice(len(nodes), 2, replace=False)
                    u, w = nodes[a], nodes[b]
                    sub.remove_edge(u, w) if sub.has_edge(u, w) else sub.add_edge(u, w)
            y = similarity_from_ged(identity_ged(sub, goal_graph), len(sub), len(goal_graph))
            x1, a1 = node_features(sub)
            x2, a2 = node_features(goal_graph)
            out.append((x1, a1, x2, a2, y, n_objects))
    return out


def sampler_for(lo: int, hi: int, swap):
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.sim.episode import LayoutSampler

    return LayoutSampler(scenario_from_dict({
        "name": f"simgnn_{lo}_{hi}", "objects": {"split": "all"},
        "episode": {"initial_objects": [lo, hi], "goal_objects": [max(1, lo // 3), hi - 1],
                    "selective": True, "clutter": lo >= 8, "swap": swap, "max_attempts": 400}}))


def generate_dataset(seeds, cache_dir: Path, progress=None) -> list:
    """All pairs for the given episode seeds, reading or writing `cache_dir/seed_NNNNN.pkl`.
    The size classes and states per episode are the module's SIZES and STATES, which
    DATA_VERSION (in the default cache folder's name) stands for: a cached seed is only valid
    for the settings that made it, so they are not arguments."""
    sizes, states = SIZES, STATES
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    samplers = {}
    pairs = []
    for seed in seeds:
        path = cache_dir / f"seed_{seed:05d}.pkl"
        if path.is_file():
            chunk = pickle.loads(path.read_bytes())
        else:
            size_class = seed % len(sizes)  # indexes `states` too
            lo, hi = sizes[size_class]
            key = (lo, hi, swap_mode(seed, sizes))
            if key not in samplers:
                samplers[key] = sampler_for(*key)
            key_sampler = samplers[key]
            chunk = episode_pairs(key_sampler, seed, np.random.default_rng([7, seed]),
                                  states=states[size_class])
            tmp = path.with_suffix(f".{os.getpid()}.tmp")  # processes may share a cache
            tmp.write_bytes(pickle.dumps(chunk))
            tmp.replace(path)
        pairs.extend((*p, seed) for p in chunk)
        if progress is not None:
            progress(seed)
    return pairs
