"""Scenario schema and strict YAML loading.

A scenario says which world to build, which objects to use, how to generate episodes and
which policy runs them. Loading is strict: an unknown key, a wrong type or an impossible
combination raises one `ScenarioError` that names the file, the field path, the value and
what would be accepted. Nothing here touches Drake.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import yaml

from tamp_rearr.errors import ScenarioError


@dataclass(frozen=True)
class CameraConfig:
    """A RealSense D415 colour stream at 640x480, mounted above the workspace looking down.

    Intrinsics: fx = fy = 616, principal point at the image centre; these are the typical
    factory calibration values of a D415 colour stream at 640x480 (Intel RealSense D400
    datasheet: 69 x 42 degree field of view at 16:9, i.e. fx ~ 616 px at 640 px width after
    the 4:3 crop). Depth is clipped to the D415's usable range for a table-top view.
    """

    width: int = 640
    height: int = 480
    fx: float = 616.0
    fy: float = 616.0
    cx: float = 319.5
    cy: float = 239.5
    depth_range: tuple[float, float] = (0.3, 1.5)
    # Camera centre in world coordinates; it looks straight down (image right = world +y).
    position: tuple[float, float, float] = (0.475, 0.0, 0.85)


@dataclass(frozen=True)
class PhysicsConfig:
    """Everything about contact simulation, in one place (fed to MultibodyPlantConfig)."""

    time_step: float = 0.001
    # Hydroelastic with fallback: the fingers are soft (hydroelastic) and every object is rigid
    # hydroelastic, so a finger's contact with an object is a patch, with friction against
    # turning; all other pairs (objects, table, bin) have no soft side and stay point contacts.
    # With point contact everywhere a fruit pinched at two points turned over in the jaw.
    contact_model: Literal["point", "hydroelastic_with_fallback"] = "hydroelastic_with_fallback"
    finger_hydroelastic_modulus: float = 5e6  # Pa, the fingers' stiffness (a firm rubber)
    discrete_contact_approximation: Literal["lagged", "similar", "sap", "tamsi"] = "lagged"
    penetration_allowance: float = 0.001
    # Coulomb friction of the table and bin (objects carry their own, 0.8, in their SDF).
    table_friction: float = 0.6
    settle_time: float = 0.6
    # Objects at rest and away from anything that moves are locked out of the contact solver
    # until something comes near (sim/world.py): physics 2.4x cheaper in a 17-object episode
    # (docs/results.md). False simulates every object at every step.
    sleeping: bool = True


BIN_WALL = 0.01  # m: thickness of the bin's walls and floor
# m: a neighbour standing taller than this (a mustard bottle, a sugar box on its end) topples
# when a pushed object is shoved into it, or when the hand's body (8 cm up at push height)
# sweeps past it, and lies wider than the jaw afterwards. Pushes keep clear of such objects:
# the proposals (policy/heuristic_actions.py) and the hand's clearance check (motion/primitives.py).
TOPPLE_HEIGHT = 0.12


@dataclass(frozen=True)
class WorldConfig:
    # Workspace on the table, world metres; the robot base is at the origin.
    workspace_x: tuple[float, float] = (0.25, 0.70)
    workspace_y: tuple[float, float] = (-0.30, 0.30)
    heightmap_resolution: float = 0.002
    camera: CameraConfig = field(default_factory=CameraConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    # Inner size and wall height of the side bin, and its centre (world x, y). It must take the
    # 10-15 objects a 16-20-object episode discards; the 30 x 24 x 10 cm bin it had lost objects
    # from its 6th to 12th drop (benchmarks/bench_bin.py, 14 objects one after another: 12 stayed
    # in that bin, 13 in a 40 x 26 x 14 cm one, all 14 in this one). Its near wall stays 8 cm
    # outside the workspace; its quarters are about as far from the base as the old bin's.
    bin_size: tuple[float, float, float] = (0.40, 0.26, 0.18)
    bin_center: tuple[float, float] = (0.45, -0.51)

    def bin_boxes(self) -> tuple[tuple[str, tuple, tuple], ...]:
        """The bin as boxes standing on the table: (name, size x y z, centre x y z), its floor
        first. The world builds the bin from these, and a policy may read them: a robot knows
        where its own bin stands (it is not an observation of the scene)."""
        (bx, by), (lx, ly, h), w = self.bin_center, self.bin_size, BIN_WALL
        return (("bin_floor", (lx + 2 * w, ly + 2 * w, w), (bx, by, w / 2)),
                ("bin_wall_near", (w, ly + 2 * w, h), (bx - lx / 2 - w / 2, by, h / 2)),
                ("bin_wall_far", (w, ly + 2 * w, h), (bx + lx / 2 + w / 2, by, h / 2)),
                ("bin_wall_left", (lx, w, h), (bx, by + ly / 2 + w / 2, h / 2)),
                ("bin_wall_right", (lx, w, h), (bx, by - ly / 2 - w / 2, h / 2)))

    def fixtures_from_above(self) -> tuple[tuple[float, float, float, float, float], ...]:
        """What besides the objects stands on the table, seen from above: (x0, x1, y0, y1, top)
        per box of the bin (the hand reaching past the workspace's edge meets its walls)."""
        return tuple((c[0] - s[0] / 2, c[0] + s[0] / 2, c[1] - s[1] / 2, c[1] + s[1] / 2, c[2] + s[2] / 2)
                     for _, s, c in self.bin_boxes())


@dataclass(frozen=True)
class ObjectsConfig:
    source: Literal["builtin", "folder"] = "builtin"
    # With source: folder, a folder of SDF/URDF model files (relative to the scenario file).
    folder: Optional[str] = None
    split: Literal["train", "test", "all"] = "all"
    # Optional allow-list of object names drawn from; empty means every object of the split.
    include: tuple[str, ...] = ()


@dataclass(frozen=True)
class EpisodeConfig:
    initial_objects: tuple[int, int] = (3, 7)
    goal_objects: tuple[int, int] = (3, 7)
    rotation: bool = True
    # true: some targets' goals lie on other objects' starting places (swaps planned); false: no
    # goal covers a starting place; "any": goals are drawn without regard to the starting places
    # (swaps happen where they fall: dense scenes, e.g. 20 objects with 10 goals, need it).
    swap: Literal[False, True, "any"] = False
    clutter: bool = False
    selective: bool = False
    # Minimum gap between objects when they are posed, metres.
    min_gap: float = 0.003
    # Length unit (metres) of positions in the clutter coefficient; see sim/clutter.py.
    clutter_length_unit: float = 0.7
    # Attempts at sampling an episode before giving up with an error.
    max_attempts: int = 200


@dataclass(frozen=True)
class MotionConfig:
    """Primitive geometry and the paper's success signals (section 3.1)."""

    # GRASP succeeded if, after lifting, the jaw is held open wider than this by an object
    # (closed on nothing it reaches 0); metres.
    grasp_width_threshold: float = 0.004
    # PUSH succeeded if at least this many depth pixels changed by more than
    # push_depth_change metres (300 px at the camera's ~1.4 mm/px is about 6 cm^2).
    push_depth_change: float = 0.01
    push_changed_pixels: int = 300
    push_length: float = 0.10
    # Height of the closed fingertips' centre (the TCP) above the table while pushing.
    push_height: float = 0.025
    # Approach and retreat: straight down / up this far from pre-grasp and pre-place poses.
    approach_height: float = 0.12
    # The held object is released this far above where it was picked up.
    release_height: float = 0.005
    # Carrying height used when direct optimisation fails, and for the bin drop.
    safe_height: float = 0.32
    # Minimum robot (and held object) clearance along planned transfers, metres.
    min_distance: float = 0.01


@dataclass(frozen=True)
class PerceptionConfig:
    # oracle: instance masks from the rendered label image (a stand-in for UOIS-Net-3D);
    # depth: from the RGB-D image alone (perception/segmentation.py).
    segmentation: Literal["oracle", "depth"] = "oracle"
    # Who decides "in the goal or not" for a grasped object, and where the placer may look:
    # matching: the goal matching the sequencing already did (perception/matching.py) decides,
    #   and the placer searches the matched goal object's region for the exact place and turn;
    # placer: the paper's way, the placer alone, anywhere on the goal image, BIN below its
    #   calibrated threshold.
    target_classification: Literal["matching", "placer"] = "matching"
    # Which action on the sequenced object: the learned push/grasp Q-maps (models/qnet.pt,
    # policy/qnet.py) or the image-geometry heuristic (policy/heuristic_actions.py).
    actions: Literal["qnet", "heuristic"] = "heuristic"


@dataclass(frozen=True)
class SequencingConfig:
    # Which scene graph Algorithm 2 compares (the paper's Table 3 ablation): accessibility,
    # position, or none (the vertices alone, Algorithm 2 still run: the goal matching alone
    # puts every object not in the goal first). unsequenced: the paper's "no scene graph" row,
    # no sequencing at all: the next object is the one whose best action the action selector
    # values most, target or not (graphs/sequencing.py).
    scene_graph: Literal["accessibility", "position", "none", "unsequenced"] = "accessibility"
    # How subgraphs are scored against the goal graph: exact graph edit distance, or the
    # learned SimGNN approximation (models/simgnn.pt).
    similarity: Literal["ged", "simgnn"] = "ged"


@dataclass(frozen=True)
class Scenario:
    name: str = "scenario"
    seed: int = 0
    episodes: int = 1
    # Executed actions per episode (plans that fail before anything moves cost none; see
    # sim/env.py's budget_left).
    step_budget: int = 40
    policy: Literal["oracle", "agent"] = "agent"
    output_dir: str = "runs/scenario"
    world: WorldConfig = field(default_factory=WorldConfig)
    objects: ObjectsConfig = field(default_factory=ObjectsConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    sequencing: SequencingConfig = field(default_factory=SequencingConfig)
    # Where the scenario was read from (not a YAML key).
    source_file: Optional[str] = field(default=None, compare=False)

    def resolve(self, relative: str) -> Path:
        """A path from the YAML, taken relative to the scenario file."""
        p = Path(relative)
        if p.is_absolute() or self.source_file is None:
            return p
        return Path(self.source_file).parent / p


# ---------------------------------------------------------------------------------------
# Strict loading

def _describe(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}"
        return "a list of " + str(len(args)) + " values (" + ", ".join(_describe(a) for a in args) + ")"
    if origin is typing.Union:
        return " or ".join(_describe(a) if a is not type(None) else "null" for a in typing.get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "a mapping with keys " + ", ".join(f.name for f in dataclasses.fields(tp) if f.name != "source_file")
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(tp, str(tp))


def _fail(file, path, value, tp_or_text) -> ScenarioError:
    expected = tp_or_text if isinstance(tp_or_text, str) else _describe(tp_or_text)
    return ScenarioError(f"{file}: field '{path}': got {value!r}; expected {expected}")


def _convert(tp, value, path: str, file: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise _fail(file, path, value, tp)
        names = {f.name: f for f in dataclasses.fields(tp) if f.name != "source_file"}
        hints = typing.get_type_hints(tp)
        unknown = [k for k in value if k not in names]
        if unknown:
            raise ScenarioError(
                f"{file}: field '{path + '.' if path else ''}{unknown[0]}': unknown key; "
                f"accepted keys{' of ' + path if path else ''}: {', '.join(names)}")
        kwargs = {k: _convert(hints[k], v, f"{path}.{k}" if path else k, file) for k, v in value.items()}
        return tp(**kwargs)
    if origin is Literal:
        # `is`/type match: YAML 1 must not pass for true, nor 0 for false
        if not any(value is a or (type(value) is type(a) and value == a) for a in typing.get_args(tp)):
            raise _fail(file, path, value, tp)
        return value
    if origin is typing.Union:
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(inner, value, path, file)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise _fail(file, path, value, tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]", file) for i, v in enumerate(value))
        if len(value) != len(args):
            raise _fail(file, path, value, tp)
        return tuple(_convert(a, v, f"{path}[{i}]", file) for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(file, path, value, tp)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(file, path, value, tp)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _fail(file, path, value, tp)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise _fail(file, path, value, tp)
        return value
    raise TypeError(f"schema type {tp} not handled")  # a bug in this module, not in the YAML


def _check_range(file, path, lo_hi, minimum, what):
    lo, hi = lo_hi
    if lo < minimum or hi < lo:
        raise _fail(file, path, list(lo_hi), f"[min, max] {what} with {minimum} <= min <= max")


def validate(s: Scenario, file: str) -> None:
    """Checks across fields that types alone cannot express."""
    for key in ("episodes", "step_budget"):
        if getattr(s, key) < 1:
            raise _fail(file, key, getattr(s, key), "an integer >= 1")
    if s.seed < 0:
        raise _fail(file, "seed", s.seed, "an integer >= 0")
    w = s.world
    for key in ("workspace_x", "workspace_y"):
        lo, hi = getattr(w, key)
        if not hi - lo >= 0.1:
            raise _fail(file, f"world.{key}", [lo, hi], "[min, max] metres with max - min >= 0.1")
    if not 0.0005 <= w.heightmap_resolution <= 0.02:
        raise _fail(file, "world.heightmap_resolution", w.heightmap_resolution, "metres in [0.0005, 0.02]")
    cam = w.camera
    if cam.width < 16 or cam.height < 16:
        raise _fail(file, "world.camera.width", [cam.width, cam.height], "image sizes of at least 16 pixels")
    near, far = cam.depth_range
    if not 0 < near < far:
        raise _fail(file, "world.camera.depth_range", [near, far], "[near, far] metres with 0 < near < far")
    if not near < cam.position[2] < far:
        raise _fail(file, "world.camera.position", list(cam.position),
                    f"a height above the table inside world.camera.depth_range {[near, far]}")
    if not 0 < w.physics.time_step <= 0.01:
        raise _fail(file, "world.physics.time_step", w.physics.time_step, "seconds in (0, 0.01]")
    if not 1e5 <= w.physics.finger_hydroelastic_modulus <= 1e9:
        raise _fail(file, "world.physics.finger_hydroelastic_modulus", w.physics.finger_hydroelastic_modulus,
                    "pascals in [1e5, 1e9]")
    e = s.episode
    _check_range(file, "episode.initial_objects", e.initial_objects, 1, "object counts")
    _check_range(file, "episode.goal_objects", e.goal_objects, 1, "object counts")
    ilo, ihi = e.initial_objects
    glo, ghi = e.goal_objects
    if not e.selective and (glo, ghi) != (ilo, ihi):
        raise _fail(file, "episode.goal_objects", [glo, ghi],
                    f"{[ilo, ihi]} (without selectivity every object is a target) or selective: true")
    if e.selective and glo > ilo - 1:
        raise _fail(file, "episode.goal_objects", [glo, ghi],
                    f"a minimum of at most {ilo - 1}: a selective episode keeps fewer objects than the "
                    f"{ilo} it may start with (episode.initial_objects)")
    if e.selective and ghi > ihi - 1:
        raise _fail(file, "episode.goal_objects", [glo, ghi],
                    f"a maximum of at most {ihi - 1}: a selective goal keeps a proper subset of the "
                    f"at most {ihi} initial objects (episode.initial_objects)")
    if e.swap is True and ilo < 2:
        raise _fail(file, "episode.initial_objects", [ilo, ihi], "at least 2 objects when swap is on")
    if not e.clutter_length_unit > 0:
        raise _fail(file, "episode.clutter_length_unit", e.clutter_length_unit, "a length in metres > 0")
    if e.max_attempts < 1:
        raise _fail(file, "episode.max_attempts", e.max_attempts, "an integer >= 1")
    if s.objects.source == "folder" and not s.objects.folder:
        raise _fail(file, "objects.folder", s.objects.folder, "a folder path when objects.source is 'folder'")


def scenario_from_dict(data, file: str = "<scenario>") -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"{file}: the top level must be a mapping of keys to values; got {type(data).__name__}")
    scenario = _convert(Scenario, data, "", file)
    scenario = dataclasses.replace(scenario, source_file=file)
    validate(scenario, file)
    return scenario


def load_scenario(path) -> Scenario:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError(f"{path}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from exc
    return scenario_from_dict(data if data is not None else {}, str(path))


def scenario_to_dict(s: Scenario) -> dict:
    d = dataclasses.asdict(s)
    d.pop("source_file", None)
    return d
