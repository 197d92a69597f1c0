"""Seeded episodes, generated as the paper's section 4.1 describes.

Pick N objects; choose the targets (all when not selective, a proper subset when
selective); lay out the initial scene (a heap when cluttered, a spread when not, judged by
the clutter coefficient); give each target a goal pose away from where it starts (random
yaw when rotation is on), with at least one goal footprint covered by another object's
initial footprint when swap is true, none covered when it is false, and goals drawn
without regard to the starting places when it is "any"; then, in physics,
settle the targets at their goals and render the goal image, and settle the full initial
scene and render it. A sample whose settled scene breaks a rule (something fell, tipped,
interpenetrates, or a swap/no-swap promise no longer holds) is rejected and resampled.

Every random choice comes from one numpy Generator seeded by (scenario seed, episode
index), and the world is reset to the same state first, so an episode is the same bit for
bit however many were generated before it.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tamp_rearr.assets.object_model import ObjectModel
from tamp_rearr.config import Scenario
from tamp_rearr.errors import EpisodeError
from tamp_rearr.sim.clutter import CLUTTER_THRESHOLD, clutter_coefficient
from tamp_rearr.sim.footprint import inside, overlap, place
from tamp_rearr.types import Observation, PlanarPose

# A target must start farther than this from its goal (the completion tolerance, 5 cm).
MIN_DISPLACEMENT = 0.05
# Settled-scene rules.
MAX_TILT = 0.35  # rad: tipped over beyond this
MAX_PENETRATION = 0.003  # m
MAX_SETTLED_SPEED = 0.05  # m/s
WORKSPACE_MARGIN = 0.005  # m, footprints stay this far inside the workspace when sampled
DROP_CLEARANCE = 0.001  # m, objects are released this far above the table


@dataclass(frozen=True)
class EpisodeSpec:
    """Ground truth of one episode (what the simulator knows; the policy sees images)."""

    scenario: str
    seed: int
    index: int
    objects: tuple[str, ...]
    targets: tuple[str, ...]
    goal_poses: dict  # target name -> PlanarPose, settled
    initial_poses: dict  # object name -> PlanarPose, settled
    swaps: tuple  # (target, occupant): target's goal footprint is covered by occupant at start
    clutter_initial: float
    clutter_goal: float | None
    attempts: int
    rejections: dict = field(default_factory=dict)

    @property
    def non_targets(self) -> tuple[str, ...]:
        return tuple(n for n in self.objects if n not in self.targets)

    def to_json(self) -> dict:
        return {
            "scenario": self.scenario, "seed": self.seed, "index": self.index,
            "objects": list(self.objects), "targets": list(self.targets),
            "goal_poses": {k: v.as_list() for k, v in self.goal_poses.items()},
            "initial_poses": {k: v.as_list() for k, v in self.initial_poses.items()},
            "swaps": [list(s) for s in self.swaps],
            "clutter_initial": self.clutter_initial, "clutter_goal": self.clutter_goal,
            "attempts": self.attempts, "rejections": dict(self.rejections),
        }

    @staticmethod
    def from_json(d: dict) -> "EpisodeSpec":
        return EpisodeSpec(
            scenario=d["scenario"], seed=d["seed"], index=d["index"], objects=tuple(d["objects"]),
            targets=tuple(d["targets"]),
            goal_poses={k: PlanarPose(*v) for k, v in d["goal_poses"].items()},
            initial_poses={k: PlanarPose(*v) for k, v in d["initial_poses"].items()},
            swaps=tuple(tuple(s) for s in d["swaps"]), clutter_initial=d["clutter_initial"],
            clutter_goal=d["clutter_goal"], attempts=d["attempts"], rejections=d.get("rejections", {}))


@dataclass(frozen=True)
class Episode:
    spec: EpisodeSpec
    goal: Observation
    initial: Observation


class _Reject(Exception):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def episode_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, index])


class LayoutSampler:
    """The geometric half of generation: which objects, which targets, where they start and
    where their goals are, by the scenario's rules. No physics, no rendering (fast), so it
    also serves for making training data."""

    def __init__(self, scenario: Scenario, pool: list[ObjectModel] | None = None):
        from tamp_rearr.assets.catalog import scenario_objects

        self.scenario = scenario
        self.pool = pool if pool is not None else scenario_objects(scenario)
        self.models = {m.name: m for m in self.pool}
        self.length_unit = scenario.episode.clutter_length_unit

    def sample(self, rng: np.random.Generator, attempts: int | None = None):
        """(objects, targets, initial poses, goal poses), resampling until the rules hold."""
        for _ in range(attempts or self.scenario.episode.max_attempts):
            try:
                return self._sample_layout(rng)
            except _Reject:
                continue
        raise EpisodeError(f"scenario {self.scenario.name!r}: no layout in "
                           f"{attempts or self.scenario.episode.max_attempts} attempts")

    def clutter(self, poses: dict) -> float:
        if len(poses) < 2:
            return 0.0  # one object alone is not clutter (the coefficient needs neighbours)
        return clutter_coefficient([(p.x, p.y) for p in poses.values()], length_unit=self.length_unit)

    # -- sampling (geometry only, fast) ----------------------------------------------------
    def _sample_layout(self, rng: np.random.Generator):
        e = self.scenario.episode
        n = int(rng.integers(e.initial_objects[0], e.initial_objects[1] + 1))
        names = [self.pool[i].name for i in sorted(rng.choice(len(self.pool), size=n, replace=False))]
        if e.selective:
            m = int(rng.integers(e.goal_objects[0], min(e.goal_objects[1], n - 1) + 1))
            targets = sorted(rng.choice(names, size=m, replace=False).tolist())
        else:
            targets = list(names)
        order = rng.permutation(names).tolist()
        initial = self._heap(order, rng) if e.clutter else self._spread(order, rng, {})
        c = self.clutter(initial)
        if e.clutter and c < CLUTTER_THRESHOLD:
            raise _Reject("initial scene not cluttered enough")
        if not e.clutter and c >= CLUTTER_THRESHOLD:
            raise _Reject("initial scene too cluttered")
        goals = self._goals(targets, initial, rng)
        return names, targets, initial, goals

    def _footprint(self, name: str, pose: PlanarPose) -> np.ndarray:
        return place(self.models[name].footprint, pose.x, pose.y, pose.yaw)

    def _pose_at(self, name: str, x: float, y: float, yaw: float) -> PlanarPose:
        return PlanarPose(float(x), float(y), float(-self.models[name].bottom_z + DROP_CLEARANCE), float(yaw))

    def _fits(self, name: str, pose: PlanarPose, placed: dict) -> bool:
        w = self.scenario.world
        poly = self._footprint(name, pose)
        if not inside(poly, w.workspace_x, w.workspace_y, WORKSPACE_MARGIN):
            return False
        gap = self.scenario.episode.min_gap
        return not any(overlap(poly, self._footprint(o, p), gap) for o, p in placed.items())

    def _spread(self, names, rng, placed: dict, tries: int = 200) -> dict:
        """Uniformly random collision-free poses over the workspace."""
        w = self.scenario.world
        out = {}
        for name in names:
            for _ in range(tries):
                pose = self._pose_at(name, rng.uniform(*w.workspace_x), rng.uniform(*w.workspace_y),
                                     rng.uniform(-np.pi, np.pi))
                if self._fits(name, pose, {**placed, **out}):
                    out[name] = pose
                    break
            else:
                raise _Reject("no free spot for an object")
        return out

    def _heap(self, names, rng) -> dict:
        """A pile: objects dropped ever farther from one centre until each one fits."""
        w = self.scenario.world
        cx = rng.uniform(w.workspace_x[0] + 0.15, w.workspace_x[1] - 0.15)
        cy = rng.uniform(w.workspace_y[0] + 0.15, w.workspace_y[1] - 0.15)
        out = {}
        radius = 0.02
        big_first = sorted(names, key=lambda n: -self.models[n].footprint_area)
        for name in big_first:
            for _ in range(2000):
                r, a = radius * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
                pose = self._pose_at(name, cx + r * np.cos(a), cy + r * np.sin(a), rng.uniform(-np.pi, np.pi))
                if self._fits(name, pose, out):
                    out[name] = pose
                    break
                radius += 0.0005  # grow slowly: the heap stays as tight as the shapes allow
            else:
                raise _Reject("no free spot for an object")
        return {n: out[n] for n in names}

    def _goals(self, targets, initial: dict, rng) -> dict:
        e = self.scenario.episode
        w = self.scenario.world
        goals: dict = {}
        order = rng.permutation(targets).tolist()
        swapped = order[:1 if len(order) < 5 else int(rng.integers(1, 3))] if e.swap is True else []
        for target in swapped:
            # This target's goal lands on another object's starting place; the other targets'
            # goals stay clear of every starting footprint, so the swaps are exactly these.
            occupant = rng.choice([n for n in initial if n != target])
            for _ in range(100):
                r, a = 0.02 * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
                o = initial[occupant]
                yaw = rng.uniform(-np.pi, np.pi) if e.rotation else initial[target].yaw
                pose = self._pose_at(target, o.x + r * np.cos(a), o.y + r * np.sin(a), yaw)
                if self._goal_ok(target, pose, initial, goals, check_cover=False):
                    goals[target] = pose
                    break
            else:
                raise _Reject("no goal for the swapped target")
        for target in order[len(swapped):]:
            for _ in range(1000):  # geometry only: cheap, and a big heap leaves little room
                yaw = rng.uniform(-np.pi, np.pi) if e.rotation else initial[target].yaw
                pose = self._pose_at(target, rng.uniform(*w.workspace_x), rng.uniform(*w.workspace_y), yaw)
                if self._goal_ok(target, pose, initial, goals, check_cover=e.swap != "any"):
                    goals[target] = pose
                    break
            else:
                raise _Reject("no free goal for a target")
        return {t: goals[t] for t in targets}

    def _goal_ok(self, target, pose, initial, goals, check_cover: bool) -> bool:
        start = initial[target]
        if np.hypot(pose.x - start.x, pose.y - start.y) <= MIN_DISPLACEMENT:
            return False
        if not self._fits(target, pose, goals):
            return False
        if check_cover:
            poly = self._footprint(target, pose)
            gap = self.scenario.episode.min_gap
            return not any(overlap(poly, self._footprint(n, p), gap) for n, p in initial.items() if n != target)
        return True

    def _covers(self, goals: dict, initial: dict) -> list[tuple[str, str]]:
        """(target, occupant) pairs where the occupant's footprint covers the target's goal."""
        pairs = []
        for t, g in goals.items():
            poly = self._footprint(t, g)
            for n, p in initial.items():
                if n != t and overlap(poly, self._footprint(n, p)):
                    pairs.append((t, n))
        return pairs



class EpisodeGenerator(LayoutSampler):
    """Generates a scenario's episodes in one reusable world holding its whole object pool."""

    def __init__(self, scenario: Scenario, pool: list[ObjectModel] | None = None, meshcat=None,
                 robot: str = "panda"):
        from tamp_rearr.sim.world import World

        super().__init__(scenario, pool)
        self.world = World(scenario.world, self.pool, meshcat=meshcat, robot=robot)

    # -- public ------------------------------------------------------------------------------
    def generate(self, index: int) -> Episode:
        """Episode `index` of the scenario; leaves the world in the episode's initial state."""
        s = self.scenario
        rng = episode_rng(s.seed, index)
        rejections: Counter = Counter()
        for attempt in range(1, s.episode.max_attempts + 1):
            try:
                layout = self._sample_layout(rng)
                return self._realise(index, layout, attempt, rejections)
            except _Reject as r:
                rejections[r.reason] += 1
        raise EpisodeError(
            f"scenario {s.name!r} episode {index}: no valid episode in {s.episode.max_attempts} attempts "
            f"(episode.max_attempts); rejections: {dict(rejections)}")

    # -- physics ---------------------------------------------------------------------------
    def _settle(self, poses: dict) -> dict:
        world = self.world
        for name, pose in poses.items():
            world.set_pose(name, pose)
        world.advance(self.scenario.world.physics.settle_time)
        names = list(poses)
        if world.max_speed(names) > MAX_SETTLED_SPEED:
            raise _Reject("still moving after settling")
        settled = {}
        w = self.scenario.world
        for name in names:
            p = world.planar_pose(name)
            if p.z < -0.02 or not (w.workspace_x[0] <= p.x <= w.workspace_x[1]
                                   and w.workspace_y[0] <= p.y <= w.workspace_y[1]):
                raise _Reject("an object left the workspace")
            if world.tilt(name) > MAX_TILT:
                raise _Reject("an object tipped over")
            settled[name] = p
        if world.deepest_penetration() > MAX_PENETRATION:
            raise _Reject("objects interpenetrate")
        return settled

    def _realise(self, index, layout, attempt, rejections) -> Episode:
        names, targets, initial, goals = layout
        e = self.scenario.episode
        self.world.reset()
        self.world.park([n for n in self.models if n not in targets])
        goal_settled = self._settle(goals)
        goal_obs = self.world.render()
        self.world.park([n for n in self.models if n not in names])
        initial_settled = self._settle(initial)
        initial_obs = self.world.render()
        swaps = self._covers(goal_settled, initial_settled)
        if e.swap is True and not swaps:
            raise _Reject("swap lost in settling")
        if e.swap is False and swaps:
            raise _Reject("a goal became covered in settling")
        spec = EpisodeSpec(
            scenario=self.scenario.name, seed=self.scenario.seed, index=index, objects=tuple(names),
            targets=tuple(targets), goal_poses=goal_settled, initial_poses=initial_settled,
            swaps=tuple(swaps), clutter_initial=self.clutter(initial_settled),
            clutter_goal=self.clutter(goal_settled) if len(goal_settled) >= 2 else None,
            attempts=attempt, rejections=dict(rejections))
        return Episode(spec, goal_obs, initial_obs)


# ---------------------------------------------------------------------------------------
# Files

def preview_image(episode: Episode) -> np.ndarray:
    """Goal and initial colour images side by side, captioned (RGB)."""
    import cv2

    s = episode.spec
    panels = []
    for title, obs in (("goal", episode.goal), ("initial", episode.initial)):
        img = obs.rgb.copy()
        cv2.rectangle(img, (0, 0), (img.shape[1], 28), (0, 0, 0), -1)
        cv2.putText(img, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        panels.append(img)
    top = np.hstack([panels[0], np.full((panels[0].shape[0], 8, 3), 255, np.uint8), panels[1]])
    caption = (f"{s.scenario} #{s.index}: {len(s.objects)} objects, {len(s.targets)} targets, "
               f"swaps {len(s.swaps)}, clutter {s.clutter_initial:.2f}")
    bar = np.full((30, top.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, caption, (8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([top, bar])


def save_episode(episode: Episode, folder: Path) -> Path:
    """Writes spec.json, goal/initial images (PNG colour, NPZ depth and labels), preview.png."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, obs in (("goal", episode.goal), ("initial", episode.initial)):
        cv2.imwrite(str(folder / f"{name}_rgb.png"), cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2BGR))
        np.savez_compressed(folder / f"{name}_rgbd.npz", rgb=obs.rgb, depth=obs.depth, label=obs.label,
                            K=obs.K, X_WC=obs.X_WC)
    cv2.imwrite(str(folder / "preview.png"), cv2.cvtColor(preview_image(episode), cv2.COLOR_RGB2BGR))
    tmp = folder / "spec.json.tmp"
    tmp.write_text(json.dumps(episode.spec.to_json(), indent=1))
    tmp.replace(folder / "spec.json")  # last, so a folder with spec.json is complete
    return folder


def load_observation(path: Path) -> Observation:
    with np.load(path) as d:
        return Observation(rgb=d["rgb"], depth=d["depth"], label=d["label"], K=d["K"], X_WC=d["X_WC"])


def load_episode(folder: Path) -> Episode:
    folder = Path(folder)
    spec = EpisodeSpec.from_json(json.loads((folder / "spec.json").read_text()))
    return Episode(spec, load_observation(folder / "goal_rgbd.npz"), load_observation(folder / "initial_rgbd.npz"))
