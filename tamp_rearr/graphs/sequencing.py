"""Object sequencing, the paper's Algorithm 2, and the image-only "which object next".

For every candidate object vertex v of the current graph, remove v and its edges and score
the subgraph against the goal graph; choose the highest similarity: the object whose
removal brings the scene closest to the goal. The similarity is pluggable (exact GED now,
SimGNN later). Objects already at their goal are not candidates (they stay in the graph).
Ties go to the object reached earliest from the robot (fewest hops), then the nearest.

"unsequenced" is the paper's Table 3 baseline with no sequencing mechanism: "the robot picks
the next object only based on PUSH and GRASP Q-value estimates". The scene graph is the
vertices alone, Algorithm 2 is not run, and the objects not at their goal are ranked by the
value the action selector gives its best action on each (`object_value`), target or not.
That differs from "none", which still runs Algorithm 2 over the vertices alone: there the goal
matching alone makes every object not in the goal score above every goal object (removing it
brings the vertex labels nearer the goal's), so the table is still cleared first.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx
import numpy as np

from tamp_rearr.graphs.ged import ged_similarity
from tamp_rearr.graphs.scene_graph import ROBOT, build_graph

AT_GOAL_TOLERANCE = 0.02  # m between a matched object's centre and its goal object's centre
MODELS = Path(__file__).resolve().parents[2] / "models"


def make_similarity(name: str, models_dir: Path = MODELS):
    """The similarity function a scenario's `sequencing.similarity` names."""
    if name == "ged":
        return ged_similarity
    if name == "simgnn":
        from tamp_rearr.graphs.simgnn import load_simgnn

        return load_simgnn(Path(models_dir) / "simgnn.pt")
    raise ValueError(f"unknown similarity {name!r}; expected 'ged' or 'simgnn'")


@dataclass(frozen=True)
class SequencingResult:
    chosen: int | None  # segment index of the object to move next (None: nothing to do)
    scores: dict  # candidate segment index -> similarity
    candidates: tuple


UNSEQUENCED = "unsequenced"


def rank_by_action_value(current: nx.Graph, values: dict) -> SequencingResult:
    """The paper's no-sequencing baseline: the object whose best action the selector values
    most (`values`: segment index -> value) goes next, ties to the nearest to the robot;
    objects at their goal are not candidates."""
    candidates = [n for n, d in current.nodes(data=True) if n != ROBOT and not d.get("at_goal")]
    if not candidates:
        return SequencingResult(None, {}, ())
    xy = nx.get_node_attributes(current, "xy")
    scores = {v: float(values[v]) for v in candidates}
    chosen = min(candidates, key=lambda v: (-scores[v], float(np.hypot(*xy[v]))))
    return SequencingResult(chosen, scores, tuple(candidates))


def sequence(current: nx.Graph, goal: nx.Graph, similarity=ged_similarity) -> SequencingResult:
    candidates = [n for n, d in current.nodes(data=True) if n != ROBOT and not d.get("at_goal")]
    if not candidates:
        return SequencingResult(None, {}, ())
    scores = {}
    for v in candidates:
        sub = current.copy()
        sub.remove_node(v)
        scores[v] = float(similarity(sub, goal))
    hops = nx.single_source_shortest_path_length(current, ROBOT)
    xy = nx.get_node_attributes(current, "xy")

    def rank(v):
        return (-round(scores[v], 12), hops.get(v, 10 ** 6), float(np.hypot(*xy[v])))

    chosen = min(candidates, key=rank)
    return SequencingResult(chosen, scores, tuple(candidates))


@dataclass
class NextObject:
    """Everything the image-only sequencing step decided, for logs and pictures."""

    chosen: int | None
    mask: np.ndarray | None = field(repr=False)
    current_segments: list = field(repr=False)
    goal_segments: list = field(repr=False)
    goal_of: dict = field(default_factory=dict)
    at_goal: set = field(default_factory=set)
    current_graph: nx.Graph | None = field(default=None, repr=False)
    goal_graph: nx.Graph | None = field(default=None, repr=False)
    scores: dict = field(default_factory=dict)
    heightmap: object = field(default=None, repr=False)
    goal_heightmap: object = field(default=None, repr=False)
    timings: dict = field(default_factory=dict)
    tracked: frozenset = frozenset()  # segments whose goal object came from `remembered`


def at_its_goal(seg, goal, grid) -> bool:
    """Whether an object's segment lies at its matched goal segment: their centroids, or the
    middles of their outlines (`outline_centre`), within AT_GOAL_TOLERANCE. The outlines for an
    object whose centroid the view weighs to one end: a Phillips screwdriver placed at its goal
    (0.3-0.9 cm off by the simulator's state) had its centroid 2.3 cm from the goal image's,
    and 6.0-6.5 cm once set down end for end, the handle weighing it; its outline middle was
    0.3-0.9 cm off. It was taken up again five times (Table 3, 20 objects, accessibility graph,
    episode 3 at 1baf4ae; `benchmarks/diag/at_goal_check.py`)."""
    from tamp_rearr.perception.segmentation import outline_centre

    if np.hypot(*np.subtract(seg.world_xy, goal.world_xy)) <= AT_GOAL_TOLERANCE:
        return True
    return bool(np.hypot(*(outline_centre(seg, grid) - outline_centre(goal, grid))) <= AT_GOAL_TOLERANCE)


def next_object(observation, goal_observation, grid, segmenter, graph_kind: str = "accessibility",
                similarity=ged_similarity, goal_cache: dict | None = None,
                remembered: dict | None = None, object_value=None) -> NextObject:
    """From the current and goal RGB-D images alone: segment both, match objects to the goal,
    build both scene graphs, run Algorithm 2. `goal_cache` (a dict) keeps the goal image's
    segmentation between calls of one episode; `remembered` (goal index -> heightmap cell) is
    the caller's memory of where goal objects are, for the matching. `object_value(heightmap,
    segment)`, the action selector's value of its best action on an object, ranks the objects
    instead of Algorithm 2 where `graph_kind` is "unsequenced" (and is needed there)."""
    if graph_kind == UNSEQUENCED and object_value is None:
        raise ValueError("the unsequenced baseline ranks objects by their action values: pass object_value")
    from tamp_rearr.perception.heightmap import make_heightmap
    from tamp_rearr.perception.matching import match_to_goal

    t = {}
    start = time.perf_counter()
    hm = make_heightmap(observation, grid)
    cache = goal_cache if goal_cache is not None else {}
    if "segments" not in cache:
        cache["heightmap"] = make_heightmap(goal_observation, grid)
        cache["segments"] = segmenter.segment(cache["heightmap"])
    goal_hm, goal_segments = cache["heightmap"], cache["segments"]
    t["heightmap_s"] = time.perf_counter() - start
    start = time.perf_counter()
    segments = segmenter.segment(hm)
    t["segmentation_s"] = time.perf_counter() - start
    start = time.perf_counter()
    matching = match_to_goal(segments, goal_segments, remembered=remembered)
    goal_by_index = {s.index: s for s in goal_segments}
    at_goal = {s.index for s in segments if matching.goal_of[s.index] is not None
               and at_its_goal(s, goal_by_index[matching.goal_of[s.index]], grid)}
    t["matching_s"] = time.perf_counter() - start
    start = time.perf_counter()
    current_graph = build_graph(graph_kind, hm, segments, matching.goal_of, at_goal)
    if ("graph", graph_kind) not in cache:
        cache[("graph", graph_kind)] = build_graph(graph_kind, goal_hm, goal_segments, None)
    goal_graph = cache[("graph", graph_kind)]
    t["graphs_s"] = time.perf_counter() - start
    start = time.perf_counter()
    if graph_kind == UNSEQUENCED:
        candidates = {s.index: s for s in segments if s.index not in at_goal}
        result = rank_by_action_value(current_graph, {i: object_value(hm, s) for i, s in candidates.items()})
    else:
        result = sequence(current_graph, goal_graph, similarity)
    t["sequencing_s"] = time.perf_counter() - start
    mask = None if result.chosen is None else next(s.mask for s in segments if s.index == result.chosen)
    return NextObject(result.chosen, mask, segments, goal_segments, dict(matching.goal_of), at_goal,
                      current_graph, goal_graph, result.scores, hm, goal_hm, t, matching.tracked)
