"""Training data for the placer: (pre-grasp crop, goal image, label) from generated episodes.

Render-only: an episode is generated (settled in Drake, goal and initial images rendered),
then a second state of its life is made by taking a random subset of objects off the table
(letting the rest settle briefly) and rendering again. For every object visible in a state,
a grasp cell is drawn inside its mask (as the Q-map's grasps land anywhere on an object),
and the sample is:

- the template input: a `CROP_STORE` crop of the 4 mm heightmap channels around the grasp
  cell, plus the object's mask (from the render labels, as the oracle segmenter gives it);
- the goal input: the goal image's 4 mm heightmap channels (shared by the episode);
- the label: for a target, for each of the 16 rotations whose turn brings the object to its
  goal yaw (modulo its symmetry; nearest bin), the feature cell where the grasp point lands
  (goal position + R(turn) (grasp point - initial position)); for a non-target, none.

Objects are partially occluded in the cluttered scenes and the mix covers 1 to 20 objects.
Each episode is cached as `episode_NNNNN.npz`: a rerun reuses what exists (resumable).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tamp_rearr.policy.nets import coarse_grid, downsample_mask, heightmap_channels
from tamp_rearr.policy.placer import CROP_STORE, NUM_ROTATIONS, crop_around, feature_grid, rotation_angles
from tamp_rearr.sim.metrics import yaw_error

# (initial objects, goal objects, selective, clutter): the mix of scenes, cycled by episode index.
SETTINGS = (((1, 5), (1, 5), False, False), ((4, 9), (1, 3), True, False), ((8, 14), (3, 7), True, True),
            ((14, 20), (5, 10), True, True))
MIN_MASK_CELLS = 12  # 4 mm cells (1.9 cm^2): smaller visible parts are not grasped


@dataclass
class PlacerSamples:
    """One episode's samples (arrays stacked over samples)."""

    goal: np.ndarray  # (4, H, W) float16
    crops: np.ndarray  # (N, 5, S, S) float16
    positives: np.ndarray  # (N, R, 2) int16 feature cell per rotation, -1 where not a positive
    is_target: np.ndarray  # (N,) bool
    names: np.ndarray  # (N,) object names
    n_objects: np.ndarray  # (N,) objects on the table in the sample's state

    def save(self, path: Path) -> None:
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, goal=self.goal, crops=self.crops, positives=self.positives,
                            is_target=self.is_target, names=self.names, n_objects=self.n_objects)
        tmp.replace(path)

    @staticmethod
    def load(path: Path) -> "PlacerSamples":
        with np.load(path, allow_pickle=False) as d:
            return PlacerSamples(d["goal"], d["crops"], d["positives"], d["is_target"], d["names"], d["n_objects"])


def scenario_for(setting, split: str, seed: int):
    from tamp_rearr.config import scenario_from_dict

    from tamp_rearr.assets.builtin_objects import builtin_library

    (lo, hi), (glo, ghi), selective, clutter = setting
    available = sum(1 for m in builtin_library().values() if split == "all" or m.split in (split, "all"))
    hi = min(hi, available)  # the training split has 17 objects; its largest scenes have 14-17
    return scenario_from_dict({
        "name": f"placer_{lo}_{hi}_{split}", "seed": seed, "objects": {"split": split},
        "episode": {"initial_objects": [lo, hi], "goal_objects": [glo, ghi], "selective": selective,
                    "clutter": clutter, "swap": False, "max_attempts": 400}})


def label_for(model, pose, goal, grasp_xy, fgrid) -> np.ndarray:
    """(R, 2) feature cells where the grasp point lands, for the rotations that bring the
    object to its goal yaw (the nearest bins, several for a symmetric object); -1 elsewhere."""
    angles = rotation_angles()
    errors = np.array([yaw_error(pose.yaw + a, goal.yaw, model.symmetry) for a in angles])
    out = np.full((NUM_ROTATIONS, 2), -1, np.int16)
    offset = np.asarray(grasp_xy) - np.array([pose.x, pose.y])
    for r in np.nonzero(errors <= errors.min() + 1e-3)[0]:
        c, s = np.cos(angles[r]), np.sin(angles[r])
        x = goal.x + c * offset[0] - s * offset[1]
        y = goal.y + s * offset[0] + c * offset[1]
        row, col = fgrid.to_cell(x, y)
        if fgrid.inside(row, col):
            out[r] = (row, col)
    return out


def state_samples(world, hm_fine, hm_net, present, spec, models, goal_channels, rng):
    """Samples for every object visible in one rendered state."""
    from scipy.ndimage import binary_erosion

    from tamp_rearr.perception.heightmap import HeightmapGrid

    net_grid = hm_net.grid
    fgrid = feature_grid(net_grid)
    channels = heightmap_channels(hm_net.color, hm_net.height)
    crops, positives, targets, names = [], [], [], []
    for name in present:
        label = world.objects[name].label
        fine = (hm_fine.label == label) & (hm_fine.height > 0.003)
        mask = downsample_mask(fine, 2, net_grid.shape)
        if mask.sum() < MIN_MASK_CELLS:
            continue
        inner = binary_erosion(mask, iterations=1)
        rows, cols = np.nonzero(inner if inner.sum() >= 4 else mask)
        k = int(rng.integers(len(rows)))
        row, col = int(rows[k]), int(cols[k])
        x, y = HeightmapGrid.to_world(net_grid, row, col)
        stack = np.concatenate([channels, mask[None].astype(np.float32)], axis=0)
        pose = world.planar_pose(name)
        is_target = name in spec.targets
        pos = (label_for(models[name], pose, spec.goal_poses[name], (float(x), float(y)), fgrid) if is_target
               else np.full((NUM_ROTATIONS, 2), -1, np.int16))
        if is_target and (pos[:, 0] < 0).all():
            continue  # the grasp point's goal falls outside the grid
        crops.append(crop_around(stack, row, col, CROP_STORE).astype(np.float16))
        positives.append(pos)
        targets.append(is_target)
        names.append(name)
    return crops, positives, targets, names


def episode_samples(generator, index: int, rng: np.random.Generator) -> PlacerSamples:
    """Generate episode `index` and its samples (initial state and a partly cleared state)."""
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap

    episode = generator.generate(index)
    world, spec, models = generator.world, episode.spec, generator.models
    fine_grid = HeightmapGrid.for_world(generator.scenario.world)
    net_grid = coarse_grid(fine_grid)
    goal_hm = make_heightmap(episode.goal, net_grid)
    goal_channels = heightmap_channels(goal_hm.color, goal_hm.height)
    all_crops, all_pos, all_t, all_names, all_n = [], [], [], [], []
    present = list(spec.objects)
    for state in range(2):
        obs = episode.initial
        if state == 1:
            removed = [n for n in present if rng.uniform() < 0.4]
            if not removed or len(removed) == len(present):
                break
            world.park(removed)
            world.advance(0.3)
            present = [n for n in present if n not in removed and world.planar_pose(n).z > -0.02]
            obs = world.render()
        out = state_samples(world, make_heightmap(obs, fine_grid), make_heightmap(obs, net_grid), present, spec,
                            models, goal_channels, rng)
        all_crops += out[0]
        all_pos += out[1]
        all_t += out[2]
        all_names += out[3]
        all_n += [len(present)] * len(out[0])
    s = CROP_STORE
    return PlacerSamples(
        goal=goal_channels.astype(np.float16),
        crops=np.stack(all_crops) if all_crops else np.zeros((0, 5, s, s), np.float16),
        positives=np.stack(all_pos) if all_pos else np.zeros((0, NUM_ROTATIONS, 2), np.int16),
        is_target=np.array(all_t, bool), names=np.array(all_names, dtype="U64"), n_objects=np.array(all_n, np.int16))


def generate_dataset(indices, cache_dir: Path, split: str = "train", seed: int = 100, progress=None) -> list[Path]:
    """Files for the given episode indices (setting = index mod 4), generating what is missing."""
    from tamp_rearr.errors import EpisodeError
    from tamp_rearr.sim.episode import EpisodeGenerator

    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    generators = {}
    paths = []
    for index in indices:
        path = cache_dir / f"episode_{index:05d}.npz"
        if not path.is_file():
            k = index % len(SETTINGS)
            if k not in generators:
                generators[k] = EpisodeGenerator(scenario_for(SETTINGS[k], split, seed))
            try:
                samples = episode_samples(generators[k], index, np.random.default_rng([seed, index, 1]))
            except EpisodeError as exc:  # an episode that cannot be generated is skipped, and said so
                if progress is not None:
                    progress(index, f"skipped: {exc}")
                continue
            samples.save(path)
        paths.append(path)
        if progress is not None:
            progress(index, None)
    return paths
