"""Training SimGNN on Algorithm 2's graph pairs (`tamp-rearr train simgnn`).

Binary cross-entropy against y = exp(-normalised GED), as in the paper; MSE reported too.
Validation episodes are held out by seed (seeds >= `train_episodes`), early stopping on the
validation loss, a checkpoint after every epoch (training resumes from it), and at the end
`models/simgnn.pt` (weights) and `models/simgnn.json` (model card).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from tamp_rearr.errors import TrainingError
from tamp_rearr.graphs.simgnn import ARCHITECTURE, NODE_FEATURES, SimGNN, batch_arrays
from tamp_rearr.train.simgnn_data import DATA_VERSION, SIZES, STATES


@dataclass
class TrainConfig:
    train_episodes: int = 240
    val_episodes: int = 40
    epochs: int = 25
    batch_size: int = 128
    # At 1e-3 the model underfitted even the small scenes' pairs alone (training MSE 1.2e-2 after 60
    # epochs; 3e-3: 4.3e-3; 1e-2: 1.7e-3). On all sizes 1e-2 lost the large graphs (held-out MSE
    # at 20 objects 1.44e-3, against 9.1e-4 at 3e-3; session 19).
    lr: float = 3e-3
    patience: int = 6
    seed: int = 0
    # The learning rate falls along a cosine from lr to lr_floor * lr over the epochs: at a
    # constant rate the validation error stalled about 2x above its best (run of session 5).
    lr_floor: float = 0.05
    # Each size class (simgnn_data.SIZES) weighs the same in the loss: 3-7-object scenes give
    # 14 % of the pairs but the widest spread of similarities (std 0.23 against 0.06 at 14-20),
    # and their error was twice the 14-20 one.
    balance_sizes: bool = True
    cache_dir: str = f"runs/simgnn_data_v{DATA_VERSION}"
    out: str = "models/simgnn.pt"
    checkpoint: str = ""  # default: runs/<out's stem>_v<DATA_VERSION>_checkpoint.pt, so each --out resumes its own

    def checkpoint_path(self) -> Path:
        return Path(self.checkpoint or f"runs/{Path(self.out).stem}_v{DATA_VERSION}_checkpoint.pt")


# What a resumed run must share with the run that wrote its checkpoint (the learning-rate
# schedule follows lr and epochs; the data and the weights follow the rest).
RUN_FIELDS = ("train_episodes", "val_episodes", "epochs", "batch_size", "lr", "seed", "lr_floor", "balance_sizes")


def size_classes(pairs) -> np.ndarray:
    """Each pair's size class: its index in SIZES, by the scene's initial object count."""
    return np.array([next(i for i, (lo, hi) in enumerate(SIZES) if p[5] <= hi) for p in pairs], dtype=int)


def size_weights(pairs) -> np.ndarray:
    """Per-pair loss weights (mean 1) that give each size class of SIZES the same total."""
    cls = size_classes(pairs)
    counts = np.bincount(cls, minlength=len(SIZES)).astype(float)
    present = counts > 0
    return len(pairs) / (present.sum() * counts[cls])


def _batches(pairs, batch_size, rng=None, weights=None):
    """Batches of pairs, each padded to its largest graph. A batch holds pairs of one size
    class: the pairwise histogram grows with the square of the padded size, and a batch drawn
    from all sizes nearly always held a 20-object graph, so every 3-object pair was padded to
    21 nodes. With an rng (training) the pairs are shuffled within each class, and the
    batches' order is shuffled."""
    cls = size_classes(pairs)
    groups = []
    for c in np.unique(cls):
        members = np.flatnonzero(cls == c)
        if rng is not None:
            members = rng.permutation(members)
        groups.extend(members[i:i + batch_size] for i in range(0, len(members), batch_size))
    order = range(len(groups)) if rng is None else rng.permutation(len(groups))
    for k in order:
        idx = groups[k]
        chunk = [pairs[j] for j in idx]
        g1 = batch_arrays([(p[0], p[1]) for p in chunk])
        g2 = batch_arrays([(p[2], p[3]) for p in chunk])
        y = torch.tensor([p[4] for p in chunk], dtype=torch.float32)
        w = torch.ones(len(chunk)) if weights is None else torch.tensor(weights[idx], dtype=torch.float32)
        yield g1, g2, y, w


def evaluate(model, pairs, batch_size=256) -> dict:
    model.eval()
    losses, errors = [], []
    with torch.no_grad():
        for g1, g2, y, _ in _batches(pairs, batch_size):
            pred = model(g1, g2).clamp(1e-6, 1 - 1e-6)
            losses.append(torch.nn.functional.binary_cross_entropy(pred, y, reduction="sum").item())
            errors.append(((pred - y) ** 2).sum().item())
    n = max(len(pairs), 1)
    return {"bce": sum(losses) / n, "mse": sum(errors) / n}


def train(cfg: TrainConfig, log=print) -> dict:
    from tamp_rearr.train.simgnn_data import generate_dataset

    ckpt = cfg.checkpoint_path()
    state = None
    if ckpt.is_file():  # a resume: first make sure it is this run's (before minutes of data)
        state = torch.load(ckpt, map_location="cpu", weights_only=False)
        before = state.get("config") or {}  # (older checkpoints did not keep it)
        differ = [f"{k}: {before[k]!r} there, {getattr(cfg, k)!r} here" for k in RUN_FIELDS
                  if k in before and before[k] != getattr(cfg, k)]
        if differ:
            raise TrainingError(f"{ckpt}: a checkpoint of another training run ({'; '.join(differ)}); delete it "
                                "to start afresh, or train with another --out")
        try:  # a checkpoint of an earlier version of the model has other layer sizes
            SimGNN().load_state_dict(state["model"])
        except (KeyError, RuntimeError) as exc:
            raise TrainingError(f"{ckpt}: a checkpoint of another version of SimGNN ({str(exc).splitlines()[0]}); "
                                "delete it to start afresh, or train with another --out") from None
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    start = time.perf_counter()
    train_seeds = range(0, cfg.train_episodes)
    val_seeds = range(cfg.train_episodes, cfg.train_episodes + cfg.val_episodes)
    train_pairs = generate_dataset(train_seeds, Path(cfg.cache_dir))
    val_pairs = generate_dataset(val_seeds, Path(cfg.cache_dir))
    log(f"data: {len(train_pairs)} training pairs ({cfg.train_episodes} episodes), {len(val_pairs)} validation pairs "
        f"({cfg.val_episodes} episodes), {time.perf_counter() - start:.0f} s")
    weights = size_weights(train_pairs) if cfg.balance_sizes else None
    model = SimGNN()
    optim = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    history, best, best_state, stale, first_epoch = [], float("inf"), None, 0, 0
    spent = 0.0  # seconds of earlier runs of this training, when it resumes
    if state is not None:  # resume
        model.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        history, best, stale, first_epoch = state["history"], state["best"], state["stale"], state["epoch"] + 1
        best_state = state["best_state"]
        # The untrained figures are the first run's (older checkpoints did not keep them).
        initial, spent = state.get("initial") or evaluate(SimGNN(), val_pairs), state.get("seconds", 0.0)
        log(f"resumed from {ckpt} after epoch {state['epoch']}")
    else:
        initial = evaluate(model, val_pairs)
    for epoch in range(first_epoch, cfg.epochs):
        rate = cfg.lr * (cfg.lr_floor + (1 - cfg.lr_floor) * 0.5 * (1 + np.cos(np.pi * epoch / max(cfg.epochs - 1, 1))))
        for group in optim.param_groups:
            group["lr"] = rate
        model.train()
        t0, total = time.perf_counter(), 0.0
        for g1, g2, y, w in _batches(train_pairs, cfg.batch_size, rng, weights):
            pred = model(g1, g2).clamp(1e-6, 1 - 1e-6)
            loss = (torch.nn.functional.binary_cross_entropy(pred, y, reduction="none") * w).mean()
            optim.zero_grad()
            loss.backward()
            optim.step()
            total += loss.item() * len(y)
        val = evaluate(model, val_pairs)
        history.append({"epoch": epoch, "lr": rate, "train_bce": total / len(train_pairs),
                        **{f"val_{k}": v for k, v in val.items()}, "seconds": time.perf_counter() - t0})
        log(f"epoch {epoch}: train BCE {total / len(train_pairs):.5f}, validation BCE {val['bce']:.5f}, "
            f"MSE {val['mse']:.2e} ({time.perf_counter() - t0:.0f} s)")
        if val["bce"] < best - 1e-6:
            best, stale = val["bce"], 0
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        else:
            stale += 1
        ckpt.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"model": model.state_dict(), "optim": optim.state_dict(), "history": history, "best": best,
                    "stale": stale, "epoch": epoch, "best_state": best_state, "initial": initial,
                    "seconds": spent + time.perf_counter() - start, "config": asdict(cfg)}, ckpt)
        if stale >= cfg.patience:
            log(f"early stop: no validation improvement for {cfg.patience} epochs")
            break
    model.load_state_dict(best_state)
    final = evaluate(model, val_pairs)
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), out)
    card = {
        "name": "simgnn", "file": out.name,
        "architecture": ARCHITECTURE,
        "node_features": NODE_FEATURES,
        "loss_weights": "each size class weighs the same" if cfg.balance_sizes else "none",
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "training_data": {"pairs": len(train_pairs), "episodes": cfg.train_episodes, "val_pairs": len(val_pairs),
                          "val_episodes": cfg.val_episodes,
                          "source": "tamp_rearr/train/simgnn_data.py: Algorithm 2 pairs from sampled episode "
                                    "layouts of 3-20 objects (goals clear of the starting places, with a swap, or "
                                    f"drawn over them; {STATES} states an episode of {SIZES} objects), labels "
                                    "exp(-GED/mean size), exact GED",
                          "data_version": DATA_VERSION},
        "config": {**asdict(cfg), "checkpoint": str(ckpt)},
        "command": f"tamp-rearr train simgnn --episodes {cfg.train_episodes} --val-episodes {cfg.val_episodes} "
                   f"--epochs {cfg.epochs} --lr {cfg.lr:g}",
        "metrics": {"val_bce": final["bce"], "val_mse": final["mse"], "untrained_val_bce": initial["bce"],
                    "untrained_val_mse": initial["mse"]},
        "history": history, "train_seconds": spent + time.perf_counter() - start,
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=1))
    log(f"wrote {out} and {out.with_suffix('.json')}: validation MSE {final['mse']:.2e}")
    return card
