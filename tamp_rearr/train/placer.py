"""Training the placer (`tamp-rearr train placer`).

Loss: binary cross-entropy over rotations and goal cells, the grasp point's goal cell at the
goal rotation(s) positive and all else negative (the paper's loss; summed over cells and
averaged over samples, so each cell's output is a probability, which the BIN threshold
needs). Each step scores `rotations_per_sample` of the 16 rotations per sample (a positive
one and the rest at random, `sample_rotations`); validation scores all 16. `loss="softmax"`
is the Transporter-style variant for comparison (cross-entropy of a softmax over all cells
and the rotations scored; non-targets then only enter through calibration).

Batches hold `episodes_per_batch` episodes times `samples_per_episode` crops, so a goal image
is encoded once per batch for several crops. Augmentation: the template crop is turned by a
random multiple of 22.5 degrees (its positives shift by as many rotation bins: the grasp
point's landing cell does not move), scene and goal are independently given brightness and
contrast jitter and height noise, and with probability 1/2 the goal image and its labels are
turned by a half-turn about the workspace centre.

Validation on held-out episodes after every `eval_every` steps: match success (predicted
cell within 5 cm of the truth and the right target/non-target call), position and yaw error,
target classification. The BIN threshold is the one that classifies the validation samples
best. Checkpoints after every evaluation; a rerun resumes.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from tamp_rearr.policy.placer import (FEATURE_STRIDE, NUM_ROTATIONS, PlacerNet, describe_architecture,
                                      rotate_crops)
from tamp_rearr.policy.nets import NET_RESOLUTION
from tamp_rearr.train.placer_data import PlacerSamples

CELL = NET_RESOLUTION * FEATURE_STRIDE  # m per score-map cell
MATCH_RADIUS = 0.05  # m: a match within this of the truth counts as a success


@dataclass
class PlacerTrainConfig:
    train_episodes: int = 600
    val_episodes: int = 80
    val_first: int = 600  # validation episodes are val_first, val_first + 1, ... (never trained on)
    steps: int = 3000
    episodes_per_batch: int = 4
    samples_per_episode: int = 4
    rotations_per_sample: int = 4  # rotations scored per training sample (sample_rotations)
    lr: float = 1e-3
    loss: str = "bce"
    eval_every: int = 500
    seed: int = 0
    cache_dir: str = "runs/placer_data/train"
    checkpoint: str = "runs/placer_checkpoint.pt"
    out: str = "models/placer.pt"
    threads: int = 0  # torch threads (0: torch's default)
    # False: train on the training episodes already cached (while another process generates
    # the rest) and pick up new ones at every evaluation.
    generate: bool = True


def load_episodes(paths) -> list[PlacerSamples]:
    out = []
    for p in paths:
        s = PlacerSamples.load(p)
        if len(s.crops):
            out.append(s)
    return out


def _jitter(x: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Brightness/contrast on the colour channels, noise on height (normalised units)."""
    x = x.clone()
    gain = float(rng.uniform(0.85, 1.15))
    shift = float(rng.uniform(-0.2, 0.2))
    x[:, :3] = x[:, :3] * gain + shift
    x[:, 3] = x[:, 3] + torch.randn_like(x[:, 3]) * 0.02
    return x


def make_batch(episodes, rng, cfg: PlacerTrainConfig, augment: bool = True):
    """crops (B, 5, S, S), goals (E, 4, H, W), labels (B, R, h, w), is_target (B,)."""
    chosen = rng.choice(len(episodes), size=min(cfg.episodes_per_batch, len(episodes)), replace=False)
    crops, goals, labels, targets = [], [], [], []
    for e in chosen:
        ep = episodes[e]
        goal = torch.from_numpy(ep.goal.astype(np.float32))
        half_turn = augment and rng.uniform() < 0.5
        if half_turn:
            goal = torch.flip(goal, dims=(1, 2))
        if augment:
            goal = _jitter(goal[None], rng)[0]
        goals.append(goal)
        h, w = goal.shape[1] // FEATURE_STRIDE, goal.shape[2] // FEATURE_STRIDE
        idx = rng.choice(len(ep.crops), size=cfg.samples_per_episode, replace=len(ep.crops) < cfg.samples_per_episode)
        for i in idx:
            crop = torch.from_numpy(ep.crops[i].astype(np.float32))
            pos = ep.positives[i].astype(np.int64).copy()
            if half_turn:  # the goal turned by pi: positives move to the flipped cell, 8 bins on
                ok = pos[:, 0] >= 0
                pos[ok] = np.stack([h - 1 - pos[ok, 0], w - 1 - pos[ok, 1]], axis=1)
                pos = np.roll(pos, NUM_ROTATIONS // 2, axis=0)
            if augment:
                k = int(rng.integers(NUM_ROTATIONS))
                if k:  # content turned by -a_k: the turn to the goal grows by a_k
                    angle = torch.tensor([-2 * np.pi * k / NUM_ROTATIONS])
                    crop = rotate_crops(crop[None], angle, out_size=crop.shape[-1])[0]
                    pos = np.roll(pos, k, axis=0)
                crop = _jitter(crop[None], rng)[0]
            label = torch.zeros(NUM_ROTATIONS, h, w)
            for r in np.nonzero(pos[:, 0] >= 0)[0]:
                label[r, pos[r, 0], pos[r, 1]] = 1.0
            crops.append(crop)
            labels.append(label)
            targets.append(bool(ep.is_target[i]))
    return torch.stack(crops), torch.stack(goals), torch.stack(labels), torch.tensor(targets)


def forward(net: PlacerNet, crops, goals, per_goal: int, rotations=None):
    return net.logits(net.goal_features(goals).repeat_interleave(per_goal, dim=0), crops, rotations)


def sample_rotations(labels: torch.Tensor, count: int, rng: np.random.Generator) -> torch.Tensor | None:
    """(B, count) rotation indices to score per sample: one where the sample's positive is
    (for a target) and the rest at random. The correlation over all 16 rotations is most of a
    training step's time; scoring 4 makes a step about three times faster, and every rotation
    still gets its negatives over the steps. None: all of them."""
    if count >= NUM_ROTATIONS:
        return None
    positive = (labels.amax(dim=(2, 3)) > 0).numpy()
    out = np.empty((len(labels), count), np.int64)
    for i, pos in enumerate(positive):
        first = [int(rng.choice(np.nonzero(pos)[0]))] if pos.any() else []
        rest = rng.permutation([r for r in range(NUM_ROTATIONS) if r not in first])[:count - len(first)]
        out[i] = first + list(rest)
    return torch.from_numpy(out)


def loss_fn(logits, labels, is_target, kind: str):
    if kind == "bce":
        return F.binary_cross_entropy_with_logits(logits, labels, reduction="sum") / len(logits)
    flat = logits.flatten(1)
    lse = torch.logsumexp(flat, dim=1)
    pos = torch.logsumexp(flat.masked_fill(labels.flatten(1) < 0.5, -1e9), dim=1)
    keep = is_target
    return (lse - pos)[keep].mean() if keep.any() else flat.sum() * 0.0


def episode_probabilities(net: PlacerNet, ep, chunk: int = 16) -> torch.Tensor:
    """Similarity probabilities (N, R, h, w) of every crop of one episode against its goal."""
    with torch.no_grad():
        g = net.goal_features(torch.from_numpy(ep.goal.astype(np.float32))[None])
        out = []
        for i0 in range(0, len(ep.crops), chunk):
            crops = torch.from_numpy(ep.crops[i0:i0 + chunk].astype(np.float32))
            logits = net.logits(g.expand(len(crops), -1, -1, -1), crops)
            out.append(torch.sigmoid(logits))
    return torch.cat(out) if out else torch.zeros(0)


def score_samples(prob, ep) -> list[dict]:
    """Per crop: the best similarity, whether it is a target, and for a target how far the
    best cell and rotation are from the nearest positive (m, degrees) and whether the cell is
    within MATCH_RADIUS."""
    rows = []
    for i in range(len(prob)):
        p = prob[i]
        r, a, b = np.unravel_index(int(torch.argmax(p)), p.shape)
        pos = ep.positives[i]
        ok = np.nonzero(pos[:, 0] >= 0)[0]
        row = {"best": float(p.max()), "target": bool(ep.is_target[i]), "name": str(ep.names[i]),
               "n": int(ep.n_objects[i]), "pos_err": np.nan, "yaw_err": np.nan, "near": False}
        if len(ok):
            d = np.hypot(pos[ok, 0] - a, pos[ok, 1] - b) * CELL
            rot = np.abs(((ok - r) + NUM_ROTATIONS / 2) % NUM_ROTATIONS - NUM_ROTATIONS / 2)
            row.update(pos_err=float(d.min()), yaw_err=float(rot.min()) * 360.0 / NUM_ROTATIONS,
                       near=bool(d.min() <= MATCH_RADIUS))
        rows.append(row)
    return rows


def match_metrics(rows: list[dict], threshold: float | None = None) -> dict | None:
    """Match success, target classification, position and yaw error over scored crops; the
    threshold is calibrated on these rows when not given."""
    if not rows:
        return None
    best = np.array([r["best"] for r in rows])
    target = np.array([r["target"] for r in rows])
    near = np.array([r["near"] for r in rows])
    pos_err, yaw_err = np.array([r["pos_err"] for r in rows]), np.array([r["yaw_err"] for r in rows])
    if threshold is None:
        threshold = calibrate_threshold(best, target)
    classified = (best >= threshold) == target
    match = np.where(target, classified & near, classified)
    return {"samples": int(len(best)), "targets": int(target.sum()), "threshold": float(threshold),
            "match_success": float(match.mean()), "target_classification": float(classified.mean()),
            "position_error_cm": float(np.nanmean(pos_err[target]) * 100) if target.any() else None,
            "position_error_cm_median": float(np.nanmedian(pos_err[target]) * 100) if target.any() else None,
            "yaw_error_deg": float(np.nanmean(yaw_err[target])) if target.any() else None,
            "within_5cm": float(near[target].mean()) if target.any() else None}


def evaluate(net: PlacerNet, episodes, threshold: float | None = None) -> dict:
    """Validation metrics over every sample of the given episodes (no augmentation)."""
    net.eval()
    rows = [row for ep in episodes for row in score_samples(episode_probabilities(net, ep), ep)]
    net.train()
    return match_metrics(rows, threshold)


def calibrate_threshold(best: np.ndarray, target: np.ndarray) -> float:
    """The threshold on the best similarity that classifies target / not-in-goal best."""
    candidates = np.unique(np.concatenate([best, [0.5]]))
    accuracy = [((best >= t) == target).mean() for t in candidates]
    i = int(np.argmax(accuracy))
    # Midway to the next candidate, so a value at the edge is not decided by rounding.
    return float(candidates[i] if i == 0 else 0.5 * (candidates[i] + candidates[i - 1]))


def train_placer(cfg: PlacerTrainConfig, log=print) -> dict:
    from tamp_rearr.train.placer_data import generate_dataset

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    start = time.perf_counter()
    cache = Path(cfg.cache_dir)
    if cfg.train_episodes > cfg.val_first:
        raise ValueError(f"train_episodes {cfg.train_episodes} would overlap the validation episodes from {cfg.val_first}")
    val_ids = range(cfg.val_first, cfg.val_first + cfg.val_episodes)
    def cached(ids):
        return [p for p in (cache / f"episode_{i:05d}.npz" for i in ids) if p.is_file()]

    if cfg.generate:
        train_files = generate_dataset(range(cfg.train_episodes), cache)
        val_eps = load_episodes(generate_dataset(val_ids, cache))
    else:
        train_files = cached(range(cfg.train_episodes))
        val_eps = load_episodes(cached(val_ids))
    train_eps = load_episodes(train_files)
    seen_files = set(train_files)
    n_train = sum(len(e.crops) for e in train_eps)
    n_val = sum(len(e.crops) for e in val_eps)
    log(f"data: {n_train} training samples ({len(train_eps)} episodes), {n_val} validation samples "
        f"({len(val_eps)} episodes), {time.perf_counter() - start:.0f} s")
    net = PlacerNet()
    optim = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    history, step, best_state, best_match = [], 0, None, -1.0
    earlier_seconds = 0.0  # spent by the runs this one resumes
    ckpt = Path(cfg.checkpoint)
    if ckpt.is_file():
        state = torch.load(ckpt, map_location="cpu", weights_only=False)
        net.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        history, step, best_state, best_match = state["history"], state["step"], state["best_state"], state["best_match"]
        earlier_seconds = float(state.get("seconds", 0.0))
        rng = np.random.default_rng([cfg.seed, step])
        log(f"resumed from {ckpt} at step {step}")
    per_goal = cfg.samples_per_episode
    running, t0 = [], time.perf_counter()
    while step < cfg.steps:
        crops, goals, labels, is_target = make_batch(train_eps, rng, cfg)
        rotations = sample_rotations(labels, cfg.rotations_per_sample, rng)
        if rotations is not None:
            labels = torch.gather(labels, 1, rotations[:, :, None, None].expand(-1, -1, *labels.shape[2:]))
        logits = forward(net, crops, goals, per_goal, rotations)
        loss = loss_fn(logits, labels, is_target, cfg.loss)
        optim.zero_grad()
        loss.backward()
        optim.step()
        running.append(loss.item())
        step += 1
        if step % 25 == 0:
            log(f"step {step}/{cfg.steps}: loss {np.mean(running[-25:]):.4f} ({(time.perf_counter() - t0) / 25:.2f} s/step)")
            t0 = time.perf_counter()
        if step % cfg.eval_every == 0 or step == cfg.steps:
            if not cfg.generate:
                new = [p for p in cached(range(cfg.train_episodes)) if p not in seen_files]
                train_eps += load_episodes(new)
                seen_files.update(new)
                n_train = sum(len(e.crops) for e in train_eps)
                log(f"training on {len(train_eps)} episodes ({n_train} samples)")
            val = evaluate(net, val_eps)
            history.append({"step": step, "train_loss": float(np.mean(running[-cfg.eval_every:])), **val})
            log(f"step {step}: validation match success {val['match_success']:.3f}, position error "
                f"{val['position_error_cm']:.2f} cm, yaw error {val['yaw_error_deg']:.1f} deg, target classification "
                f"{val['target_classification']:.3f} (threshold {val['threshold']:.3f})")
            if val["match_success"] > best_match:
                best_match = val["match_success"]
                best_state = {k: v.clone() for k, v in net.state_dict().items()}
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            torch.save({"model": net.state_dict(), "optim": optim.state_dict(), "history": history, "step": step,
                        "best_state": best_state, "best_match": best_match,
                        "seconds": earlier_seconds + time.perf_counter() - start}, ckpt)
    net.load_state_dict(best_state)
    final = evaluate(net, val_eps)
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": net.state_dict(), "threshold": final["threshold"]}, out)
    card = {
        "name": "placer", "file": out.name, "architecture": describe_architecture(),
        "inputs": "4 mm RGB-D heightmaps (colour normalised by fixed means, height x 10), template with the "
                  "grasped object's mask; crop 48 cells (19.2 cm); score maps 16 x 75 x 56 at 8 mm",
        "loss": cfg.loss, "threshold": final["threshold"],
        "training_data": {"samples": n_train, "episodes": len(train_eps), "val_samples": n_val,
                          "val_episodes": len(val_eps), "objects": "training split (17 objects)",
                          "source": "tamp_rearr/train/placer_data.py: generated episodes of 1-17 objects, initial "
                                    "and partly cleared states, grasp cells drawn in each visible object's mask"},
        "config": asdict(cfg),
        "command": f"tamp-rearr train placer --episodes {cfg.train_episodes} --val-episodes {cfg.val_episodes} "
                   f"--steps {cfg.steps} --loss {cfg.loss}" + ("" if cfg.generate else " --cached-only"),
        "metrics": final, "history": history, "train_seconds": earlier_seconds + time.perf_counter() - start,
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=1))
    log(f"wrote {out} and {out.with_suffix('.json')}: validation match success {final['match_success']:.3f}")
    return card
