"""Self-supervised deep Q-learning of the push and grasp Q-maps (`tamp-rearr train qnet`).

Experience comes from the gantry hand (assets/gantry_hand.py, motion/hand_primitives.py) in
cluttered scenes of the training objects (`scenarios/train_qnet.yaml`), so each action costs
about two seconds instead of the arm's fifteen. One iteration, as in VPG:

1. render, build the 4 mm heightmap, run the network over all rotations;
2. label the previous action: y = r + discount * max Q(next state) (no future at a cleared
   table), train on it and put it in the replay memory;
3. choose an action: epsilon-greedy over the cells `qnet.action_masks` allows (epsilon from
   `epsilon_start` down to `epsilon_end` over `epsilon_iterations`); an exploring action is,
   with probability `demonstrated_fraction`, the image-geometry heuristic's grasp of a random
   object put on the network's cells and rotations (a demonstrator: random grasps in clutter
   succeed ~10 % of the time, too rarely to learn from in the few thousand actions this
   machine affords), else a random primitive, cell and rotation; execute it, a grasp at the
   height the deployed Q-map selector would use (`heuristic_actions.q_grasp_z`: above a
   fruit's middle, low enough for the pads to reach a shaft), so that what is learned is
   the value of the grasps the agent makes;
4. reward by the paper's signals: 1.0 for a grasp whose jaw stays open after the lift, 0.5
   for a push that changes enough of the depth image, 0 otherwise, and 0 for a push that
   sends an object out of the workspace (the depth changes, but nothing was gained);
5. replay: `replay_samples` past transitions, half successes and half failures, each class
   drawn with probability growing with its surprise |Q - y| (prioritised replay), flipped
   left-right and/or top-bottom at random (the actions' cells and angles flipped with them).

Huber loss on the executed cell and rotation only; Adam. A scene ends when nothing is left
on the table, after `actions_per_object` x objects actions, or after `failures_in_row`
actions in a row without reward; then the next scene. Objects grasped leave the scene (as if
dropped in the bin); objects pushed out of the workspace are taken away (sim/hand_env.py).

Checkpoints every `checkpoint_every` iterations in `out_dir` (network, optimiser, replay
labels, log) with each transition's input kept as a file; a rerun resumes (from the checkpoint
alone, with the replay memory empty, where the input files are gone). Each checkpoint
also exports `models/qnet.pt`, `models/qnet.json` and the training curve `models/qnet.png`.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from tamp_rearr.policy.qnet import (NUM_ROTATIONS, QNet, action_masks, describe_architecture, grasp_angles,
                                    grasp_height, push_angles, q_maps, select_action)

REPLAY_LIMIT = 20000  # transitions kept for replay (the oldest drop out beyond it)


@dataclass
class QTrainConfig:
    iterations: int = 2000
    scenario: str = "scenarios/train_qnet.yaml"
    out_dir: str = "runs/qnet"
    models_dir: str = "models"
    trunk: str = "compact"
    lr: float = 2e-4
    weight_decay: float = 2e-5
    # Future-reward discount. VPG's 0.5 overestimates badly from scratch: the max over ~500 000
    # noisy cells and rotations of the next state feeds back into every label, and after 550
    # actions greedy grasps were valued 2.2 whether they held or not. 0.2 keeps a future term
    # while the immediate reward dominates the label.
    discount: float = 0.2
    epsilon_start: float = 0.6
    epsilon_end: float = 0.15
    epsilon_iterations: int = 1500
    replay_samples: int = 10
    # Of the exploring actions, this fraction is the heuristic's grasp of a random object (a
    # demonstrator: clutter gives random grasps ~10 % success, too few positives to learn from).
    demonstrated_fraction: float = 0.5
    surprise_power: float = 2.0
    actions_per_object: float = 2.0
    failures_in_row: int = 8
    checkpoint_every: int = 50
    seed: int = 0
    threads: int = 1


@dataclass
class Transition:
    index: int
    kind: str
    rotation: int
    row: int
    col: int
    reward: float
    q: float  # the network's value when the action was chosen
    label: float = float("nan")
    surprise: float = 1.0


def epsilon(cfg: QTrainConfig, iteration: int) -> float:
    f = min(1.0, iteration / max(1, cfg.epsilon_iterations))
    return cfg.epsilon_start + f * (cfg.epsilon_end - cfg.epsilon_start)


def flip_action(kind: str, rotation: int, row: int, col: int, shape, flip_rows: bool, flip_cols: bool):
    """The same action in a heightmap mirrored in y (rows) and/or x (columns). Rows are y and
    columns x, so a y-mirror turns angle a into -a and an x-mirror into pi - a; grasp angles
    live in [0, pi) (a + pi is the same grasp), push angles in [0, 2 pi)."""
    h, w = shape
    n = NUM_ROTATIONS
    if flip_rows:
        row, rotation = h - 1 - row, (-rotation) % n  # -a: on both grids index -r
    if flip_cols:
        col = w - 1 - col
        # pi - a: grasp index (n - r) mod n (pi-periodic grid of n steps over pi); push index
        # (n/2 - r) mod n (n steps over 2 pi).
        rotation = (n - rotation) % n if kind == "GRASP" else (n // 2 - rotation) % n
    return rotation, row, col


def flip_input(x: np.ndarray, flip_rows: bool, flip_cols: bool) -> np.ndarray:
    if flip_rows:
        x = x[:, ::-1]
    if flip_cols:
        x = x[:, :, ::-1]
    return np.ascontiguousarray(x)


def train_on(net: QNet, optim, x: np.ndarray, t: Transition, flips=(False, False)) -> tuple[float, float]:
    """One Huber-loss step on a transition's executed cell and rotation; (loss, Q before)."""
    rotation, row, col = flip_action(t.kind, t.rotation, t.row, t.col, x.shape[1:], *flips)
    net.train()
    push, grasp = net(torch.from_numpy(flip_input(x, *flips))[None].float(), which=[(t.kind, rotation)])
    q = (grasp if t.kind == "GRASP" else push)[0, rotation, row, col]
    loss = F.smooth_l1_loss(q, torch.tensor(float(t.label)))
    optim.zero_grad()
    loss.backward()
    optim.step()
    return float(loss.item()), float(q.item())


def best_valid_q(push_q, grasp_q, push_mask, grasp_mask) -> float:
    values = [float(np.max(m[:, k])) for m, k in ((push_q, push_mask), (grasp_q, grasp_mask)) if k.any()]
    return max(values) if values else 0.0


class QTrainer:
    """Holds the network, the replay memory and the scene; `run()` trains to `iterations`."""

    def __init__(self, cfg: QTrainConfig, log=print):
        from tamp_rearr.config import load_scenario
        from tamp_rearr.perception.heightmap import HeightmapGrid
        from tamp_rearr.policy.nets import coarse_grid
        from tamp_rearr.sim.hand_env import HandEnv

        self.cfg, self.log = cfg, log
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.scenario = load_scenario(cfg.scenario)
        self.env = HandEnv(self.scenario)
        self.fine_grid = HeightmapGrid.for_world(self.scenario.world)  # the agent's 2 mm grid
        self.grid = coarse_grid(self.fine_grid)
        self._obs = None  # the last observation (the state the next action starts from)
        self.net = QNet(cfg.trunk)
        self.optim = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.out = Path(cfg.out_dir)
        (self.out / "replay").mkdir(parents=True, exist_ok=True)
        self.replay: list[Transition] = []
        self.inputs: dict[int, np.ndarray] = {}
        self.history: list[dict] = []  # one row per executed action
        self.iteration, self.scene = 0, 0
        self.rng = np.random.default_rng(cfg.seed)
        self._resume()

    # -- persistence -----------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.pt"

    def _resume(self) -> None:
        if not self.checkpoint_path.is_file():
            return
        state = torch.load(self.checkpoint_path, map_location="cpu", weights_only=False)
        self.net.load_state_dict(state["model"])
        self.optim.load_state_dict(state["optim"])
        self.iteration, self.scene, self.history = state["iteration"], state["scene"], state["history"]
        # A transition whose input file is gone (the run folder copied without its replay/, or
        # a checkpoint carried to another machine alone) leaves the replay: the network, the
        # optimiser and the log go on, and the memory fills again from new actions.
        kept, missing = [], 0
        for t in (Transition(**t) for t in state["replay"]):
            path = self.out / "replay" / f"{t.index:06d}.npz"
            if not path.is_file():
                missing += 1
                continue
            with np.load(path) as f:
                self.inputs[t.index] = f["x"]
            kept.append(t)
        self.replay = kept
        if missing:
            self.log(f"{missing} of {missing + len(kept)} replay transitions have no input in "
                     f"{self.out / 'replay'}: left out of the replay memory")
        old = state.get("config", {}).get("discount", self.cfg.discount)
        if old != self.cfg.discount:  # relabel: y = r + new * future, the stored future kept
            for t in self.replay:
                t.label = t.reward + (self.cfg.discount / old) * (t.label - t.reward) if old else t.reward
            self.log(f"relabelled the replay for discount {self.cfg.discount} (was {old})")
        self.rng = np.random.default_rng([self.cfg.seed, self.iteration])
        self.log(f"resumed from {self.checkpoint_path} at iteration {self.iteration}, scene {self.scene}, "
                 f"{len(self.replay)} transitions in replay")

    def save(self) -> None:
        tmp = self.checkpoint_path.with_suffix(".tmp")
        torch.save({"model": self.net.state_dict(), "optim": self.optim.state_dict(), "iteration": self.iteration,
                    "scene": self.scene, "history": self.history, "replay": [asdict(t) for t in self.replay],
                    "config": asdict(self.cfg)}, tmp)
        tmp.replace(self.checkpoint_path)
        export(self.net, self.history, self.cfg, Path(self.cfg.models_dir), len(self.replay))

    def _remember(self, x: np.ndarray, t: Transition) -> None:
        self.replay.append(t)
        self.inputs[t.index] = x.astype(np.float16)
        np.savez_compressed(self.out / "replay" / f"{t.index:06d}.npz", x=self.inputs[t.index])
        while len(self.replay) > REPLAY_LIMIT:
            old = self.replay.pop(0)
            self.inputs.pop(old.index, None)

    # -- the scene ---------------------------------------------------------------------------
    def _new_scene(self):
        from tamp_rearr.errors import EpisodeError

        while True:
            try:
                self.env.reset(self.scene)
                self.scene += 1
                return len(self.env.episode.spec.objects)
            except EpisodeError as exc:  # a layout that cannot be made: take the next one
                self.log(f"scene {self.scene}: {exc}")
                self.scene += 1

    def _observe(self):
        from tamp_rearr.perception.heightmap import make_heightmap
        from tamp_rearr.policy.nets import heightmap_channels

        self._obs = self.env.observe()
        hm = make_heightmap(self._obs, self.grid)
        return hm, heightmap_channels(hm.color, hm.height)

    def _grasp_z(self, x: float, y: float, z: float, theta: float) -> float:
        """The height the deployed Q-map selector would grasp at (`heuristic_actions.q_grasp_z`),
        with the object under (x, y) segmented from the render's labels (training may look); the
        heightmap's own where nothing is there."""
        from tamp_rearr.perception.heightmap import make_heightmap
        from tamp_rearr.perception.segmentation import OracleSegmenter
        from tamp_rearr.policy.heuristic_actions import Proposal, q_grasp_z

        fine = make_heightmap(self._obs, self.fine_grid)
        row, col = (int(v) for v in self.fine_grid.to_cell(x, y))
        if not self.fine_grid.inside(row, col):
            return z
        # The object under the network's 4 mm cell: the segment with most 2 mm cells around it.
        near = lambda s: int(s.mask[max(row - 1, 0):row + 2, max(col - 1, 0):col + 2].sum())  # noqa: E731
        under = max(OracleSegmenter().segment(fine), key=near, default=None)
        if under is None or near(under) == 0:
            return z
        return q_grasp_z(fine, under.mask, Proposal("GRASP", x, y, z, theta, ""))

    # -- acting ------------------------------------------------------------------------------
    def _choose(self, push_q, grasp_q, push_mask, grasp_mask, eps: float, hm):
        """(kind, rotation, row, col, how): greedy, or with probability eps an exploring action."""
        if self.rng.random() < eps:
            u = self.rng.random()
            if u < self.cfg.demonstrated_fraction:
                shown = self._demonstration(hm, grasp_mask)
                if shown is not None:
                    return (*shown, "demonstration")
            kinds = [k for k, m in (("PUSH", push_mask), ("GRASP", grasp_mask)) if m.any()]
            kind = str(self.rng.choice(kinds))
            rows, cols = np.nonzero(grasp_mask if kind == "GRASP" else push_mask)
            i = int(self.rng.integers(len(rows)))
            r = int(self.rng.integers(NUM_ROTATIONS))
            return kind, r, int(rows[i]), int(cols[i]), "random"
        best = select_action(push_q, grasp_q, grasp_mask, hm.height, self.grid, push_mask=push_mask)
        return best.kind, best.rotation, best.row, best.col, "greedy"

    def _demonstration(self, hm, grasp_mask):
        """The image-geometry heuristic's grasp of a random object (segments from the render's
        labels: training may look), on the network's grid and rotations. Exploration only:
        its outcome is labelled by the same success signal as every other action."""
        from tamp_rearr.perception.segmentation import OracleSegmenter
        from tamp_rearr.policy.heuristic_actions import grasp_proposals

        segments = [s for s in OracleSegmenter().segment(hm) if s.area >= 10]
        if not segments:
            return None
        seg = segments[int(self.rng.integers(len(segments)))]
        proposals = grasp_proposals(hm, seg)
        if not proposals:
            return None
        p = proposals[0]
        row, col = (int(v) for v in self.grid.to_cell(p.x, p.y))
        if not (self.grid.inside(row, col) and grasp_mask[row, col]):
            return None
        r = int(np.round((p.theta % np.pi) / (np.pi / NUM_ROTATIONS))) % NUM_ROTATIONS
        return "GRASP", r, row, col

    def _execute(self, kind, r, row, col, height):
        from tamp_rearr.sim.env import Action

        x, y = (float(v) for v in self.grid.to_world(row, col))
        if kind == "GRASP":
            theta = float(grasp_angles()[r])
            z = self._grasp_z(x, y, grasp_height(height, row, col, self.grid.resolution), theta)
            record = self.env.execute(Action("GRASP", x, y, z, theta))
            if self.env.holding:
                self.env.execute(Action("DISCARD"))
            return (1.0 if record.success else 0.0), record.success, record.reason
        lost_before = len(self.env.lost)
        record = self.env.execute(Action("PUSH", x, y, 0.0, float(push_angles()[r])))
        if len(self.env.lost) > lost_before:
            # The depth changed because an object left the workspace: no reward (the run of the
            # first shipped weights paid 0.5 for these until iteration 1400, and the network
            # learned to make them).
            return 0.0, False, record.reason + "; pushed an object out of the workspace"
        return (0.5 if record.success else 0.0), record.success, record.reason

    def _replay_step(self, exclude: int) -> list[float]:
        losses = []
        pool = [t for t in self.replay if t.index != exclude and np.isfinite(t.label)]
        for k in range(self.cfg.replay_samples):
            want_success = k % 2 == 0
            group = [t for t in pool if (t.reward > 0) == want_success] or pool
            if not group:
                break
            weight = np.array([t.surprise for t in group]) ** self.cfg.surprise_power + 1e-3
            t = group[int(self.rng.choice(len(group), p=weight / weight.sum()))]
            flips = (bool(self.rng.random() < 0.5), bool(self.rng.random() < 0.5))
            loss, q = train_on(self.net, self.optim, self.inputs[t.index].astype(np.float32), t, flips)
            t.surprise = abs(q - t.label)
            losses.append(loss)
        return losses

    def run(self) -> dict:
        cfg = self.cfg
        pending, pending_x = None, None
        objects, actions, failures = self._new_scene(), 0, 0
        hm, x = self._observe()
        t0 = time.perf_counter()
        while self.iteration < cfg.iterations:
            push_mask, grasp_mask = action_masks(hm.height, self.grid.resolution)
            push_q, grasp_q = q_maps(self.net, x)
            cleared = not grasp_mask.any()
            if pending is not None:
                self._label(pending, pending_x, push_q, grasp_q, push_mask, grasp_mask)
                pending = None
            if cleared or actions >= cfg.actions_per_object * objects or failures >= cfg.failures_in_row:
                objects, actions, failures = self._new_scene(), 0, 0
                hm, x = self._observe()
                continue
            eps = epsilon(cfg, self.iteration)
            kind, r, row, col, how = self._choose(push_q, grasp_q, push_mask, grasp_mask, eps, hm)
            q_chosen = float((grasp_q if kind == "GRASP" else push_q)[r, row, col])
            reward, success, reason = self._execute(kind, r, row, col, hm.height)
            pending, pending_x = Transition(self.iteration, kind, r, row, col, reward, q_chosen), x
            self.history.append({"iteration": self.iteration, "scene": self.scene - 1, "kind": kind, "rotation": r,
                                 "cell": [row, col], "q": q_chosen, "reward": reward, "success": success,
                                 "explored": how != "greedy", "how": how, "epsilon": eps, "reason": reason})
            actions += 1
            failures = 0 if reward > 0 else failures + 1
            self._replay_step(exclude=self.iteration)
            self.iteration += 1
            hm, x = self._observe()
            if self.iteration % 10 == 0:
                self.log(progress_line(self.history, self.iteration, cfg.iterations,
                                       (time.perf_counter() - t0) / 10))
                t0 = time.perf_counter()
            if self.iteration == cfg.iterations:  # the last action's label needs the state it left
                push_mask, grasp_mask = action_masks(hm.height, self.grid.resolution)
                self._label(pending, pending_x, *q_maps(self.net, x), push_mask, grasp_mask)
                pending = None
            if self.iteration % cfg.checkpoint_every == 0 or self.iteration == cfg.iterations:
                self.save()
        return summary(self.history)

    def _label(self, t: Transition, x, push_q, grasp_q, push_mask, grasp_mask) -> None:
        """y = r + discount * max Q of the state the action left (0 at a cleared table); one
        training step on it, then into the replay memory."""
        future = 0.0 if not grasp_mask.any() else best_valid_q(push_q, grasp_q, push_mask, grasp_mask)
        t.label = t.reward + self.cfg.discount * future
        loss, q = train_on(self.net, self.optim, x, t)
        t.surprise = abs(q - t.label)
        self._remember(x, t)
        self.history[-1]["loss"] = loss


def running_rate(rows: list[dict], kind: str, window: int = 100, greedy_only: bool = False) -> list[tuple]:
    """(iteration, success rate over the last `window` actions of `kind`) after each one."""
    picked = [r for r in rows if r["kind"] == kind and (not greedy_only or not r["explored"])]
    out = []
    for i in range(len(picked)):
        chunk = picked[max(0, i + 1 - window):i + 1]
        out.append((picked[i]["iteration"], float(np.mean([c["success"] for c in chunk]))))
    return out


def summary(rows: list[dict], window: int = 200) -> dict:
    last = rows[-window:]
    grasps = [r for r in last if r["kind"] == "GRASP"]
    greedy = [r for r in grasps if not r["explored"]]
    pushes = [r for r in last if r["kind"] == "PUSH"]
    return {"iterations": len(rows), "window": len(last),
            "grasp_success": float(np.mean([r["success"] for r in grasps])) if grasps else None,
            "greedy_grasp_success": float(np.mean([r["success"] for r in greedy])) if greedy else None,
            "push_success": float(np.mean([r["success"] for r in pushes])) if pushes else None,
            "push_fraction": len(pushes) / max(1, len(last))}


def progress_line(rows, iteration, total, seconds_per_iteration) -> str:
    s = summary(rows, window=100)
    fmt = lambda v: "-" if v is None else f"{100 * v:.0f} %"  # noqa: E731
    return (f"iteration {iteration}/{total}: grasp success (last 100 actions) {fmt(s['grasp_success'])}, greedy "
            f"{fmt(s['greedy_grasp_success'])}, push success {fmt(s['push_success'])}, pushes "
            f"{100 * s['push_fraction']:.0f} %, {seconds_per_iteration:.1f} s/iteration")


def export(net: QNet, history: list[dict], cfg: QTrainConfig, models_dir: Path, replay_size: int) -> None:
    """models/qnet.pt (weights), qnet.json (model card) and qnet.png (training curve)."""
    models_dir.mkdir(parents=True, exist_ok=True)
    weights = models_dir / "qnet.pt"
    tmp = weights.with_suffix(".tmp")
    torch.save({"model": net.state_dict(), "trunk": cfg.trunk}, tmp)
    tmp.replace(weights)
    curve = running_rate(history, "GRASP")
    card = {
        "name": "qnet", "file": weights.name, "architecture": describe_architecture(cfg.trunk),
        "inputs": "4 mm RGB-D heightmap of the workspace (colour normalised by fixed means, height x 10)",
        "outputs": "Q values: 16 PUSH rotations over [0, 2 pi), 16 GRASP rotations over [0, pi), per cell",
        "training": {"method": "self-supervised deep Q-learning (VPG-style), tamp_rearr/train/qnet.py",
                     "robot": "gantry-mounted Panda hand (assets/gantry_hand.py) with the Panda's fingers and gains",
                     "scenes": cfg.scenario, "objects": "training split only",
                     "reward": "grasp 1.0 (jaw open > grasp_width_threshold after the lift), push 0.5 (depth "
                               "changed, push_changed_pixels), else 0; 0 for a push that sends an object out of the "
                               "workspace",
                     "grasp_height": "qnet.grasp_height, then heuristic_actions.q_grasp_z on the 2 mm "
                                     "heightmap (as the Q-map selector grasps)",
                     "discount": cfg.discount, "loss": "Huber on the executed cell and rotation",
                     "replay": f"prioritised by surprise (power {cfg.surprise_power}), balanced successes / failures, "
                               f"{cfg.replay_samples} samples per iteration, random mirror flips",
                     "exploration": f"epsilon {cfg.epsilon_start} -> {cfg.epsilon_end} over {cfg.epsilon_iterations} "
                                    f"iterations; of exploring actions {cfg.demonstrated_fraction} heuristic grasps "
                                    f"of a random object, the rest random cells and rotations",
                     "replay_size": replay_size},
        "config": asdict(cfg),
        "iterations_done": len(history),
        "command": f"tamp-rearr train qnet --iterations {len(history)}",
        "metrics": summary(history),
        "curve": {"grasp_success_last_100_grasps": curve[::10] + curve[-1:]},
    }
    (models_dir / "qnet.json").write_text(json.dumps(card, indent=1))
    plot_curve(history, models_dir / "qnet.png")


def plot_curve(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    for label, rows in (("all grasps", running_rate(history, "GRASP")),
                        ("greedy grasps", running_rate(history, "GRASP", greedy_only=True)),
                        ("pushes", running_rate(history, "PUSH"))):
        if rows:
            it, rate = zip(*rows)
            ax.plot(it, 100 * np.array(rate), label=label)
    ax.set_xlabel("training iteration (actions)")
    ax.set_ylabel("success over the last 100 (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("Q-network training in simulation (gantry hand)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def train_qnet(cfg: QTrainConfig, log=print) -> dict:
    trainer = QTrainer(cfg, log)
    result = trainer.run()
    log(f"done: {result}")
    return result
