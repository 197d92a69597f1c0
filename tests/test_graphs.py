"""Scene graphs (Algorithm 1), graph edit distance and sequencing (Algorithm 2)."""

import networkx as nx
import numpy as np
import pytest

from tamp_rearr.config import WorldConfig
from tamp_rearr.graphs.ged import astar_ged, graph_edit_distance, identity_ged, similarity_from_ged
from tamp_rearr.graphs.scene_graph import ROBOT, accessibility_graph, build_graph, empty_graph, position_graph
from tamp_rearr.graphs.sequencing import (AT_GOAL_TOLERANCE, at_its_goal, next_object, rank_by_action_value,
                                          sequence)
from tamp_rearr.perception.heightmap import Heightmap, HeightmapGrid
from tamp_rearr.perception.segmentation import OracleSegmenter, describe

GRID = HeightmapGrid.for_world(WorldConfig())


def scene_of_discs(discs):
    """A synthetic heightmap with round objects: [(x, y, radius, height), ...]."""
    h, w = GRID.shape
    rows, cols = np.mgrid[0:h, 0:w]
    x, y = GRID.to_world(rows, cols)
    height = np.zeros((h, w), np.float32)
    masks = []
    for cx, cy, r, z in discs:
        m = np.hypot(x - cx, y - cy) <= r
        height[m] = z
        masks.append(m)
    color = np.full((h, w, 3), 180, np.uint8)
    hm = Heightmap(GRID, color, height, np.zeros((h, w), np.int32))
    return hm, [describe(i, m, hm) for i, m in enumerate(masks)]


def test_isolated_object_connects_straight_to_the_robot():
    hm, segs = scene_of_discs([(0.45, 0.0, 0.03, 0.05)])
    g = accessibility_graph(hm, segs)
    assert set(g.edges()) == {(ROBOT, 0)}


def test_boxed_in_object_is_reached_only_through_its_blockers():
    ring = [(0.5 + 0.075 * np.cos(a), 0.075 * np.sin(a), 0.03, 0.05) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
    hm, segs = scene_of_discs([(0.5, 0.0, 0.025, 0.05)] + ring)
    g = accessibility_graph(hm, segs)
    assert not g.has_edge(ROBOT, 0)
    path = nx.shortest_path(g, ROBOT, 0)
    assert len(path) >= 3 and all(v != 0 for v in path[1:-1])  # via at least one blocker
    assert g.degree(0) >= 1
    # The blockers facing the robot are reached directly.
    near = min(range(1, 9), key=lambda i: segs[i].world_xy[0])
    assert g.has_edge(ROBOT, near)


def test_position_graph_links_neighbours_within_the_radius():
    hm, segs = scene_of_discs([(0.4, 0.0, 0.02, 0.04), (0.48, 0.0, 0.02, 0.04), (0.65, 0.2, 0.02, 0.04)])
    g = position_graph(segs)
    assert g.has_edge(0, 1) and not g.has_edge(1, 2) and g.has_edge(ROBOT, 0)
    assert build_graph("none", hm, segs).number_of_edges() == 0


def random_labelled(rng, n, labels, p=0.5):
    g = nx.Graph()
    for i in range(n):
        g.add_node(i, label=labels[i])
    for i in range(n):
        for j in range(i + 1, n):
            if rng.uniform() < p:
                g.add_edge(i, j)
    return g


def test_astar_matches_networkx_and_the_fast_path_matches_astar():
    rng = np.random.default_rng(3)
    names = [f"goal:{i}" for i in range(6)] + ["robot"]
    for _ in range(25):
        n1, n2 = rng.integers(2, 6, size=2)
        g1 = random_labelled(rng, n1, list(rng.choice(names, n1, replace=False)))
        g2 = random_labelled(rng, n2, list(rng.choice(names, n2, replace=False)))
        reference = nx.graph_edit_distance(g1, g2, node_match=lambda a, b: a["label"] == b["label"])
        assert astar_ged(g1, g2, relabel_cost=1.0) == pytest.approx(reference)
        assert identity_ged(g1, g2) == pytest.approx(astar_ged(g1, g2))  # relabelling forbidden
        assert graph_edit_distance(g1, g2) == (pytest.approx(identity_ged(g1, g2)), "identity")


def test_similarity_is_one_for_identical_graphs():
    g = random_labelled(np.random.default_rng(0), 4, ["robot", "goal:0", "goal:1", "goal:2"])
    assert similarity_from_ged(identity_ged(g, g.copy()), len(g), len(g)) == 1.0


def test_sequencing_moves_the_blocking_non_target_before_the_target():
    ring = [(0.5 + 0.075 * np.cos(a), 0.075 * np.sin(a), 0.03, 0.05) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
    hm, segs = scene_of_discs([(0.5, 0.0, 0.025, 0.05)] + ring)
    goal_of = {0: 0, **{i: None for i in range(1, 9)}}  # the boxed-in object is the only target
    current = accessibility_graph(hm, segs, goal_of)
    goal_hm, goal_segs = scene_of_discs([(0.45, 0.15, 0.025, 0.05)])
    goal = accessibility_graph(goal_hm, goal_segs)
    result = sequence(current, goal)
    assert result.chosen != 0 and goal_of[result.chosen] is None
    # And it is one of the blockers on the target's way from the robot.
    assert result.chosen in nx.shortest_path(current, ROBOT, 0)


def test_without_sequencing_the_object_the_actions_rate_best_goes_next_target_or_not():
    # The paper's Table 3 "no scene graph" row: no sequencing, the next object by the action
    # values alone. A target lies free; eight non-targets ring a ninth, every grasp of them
    # meeting a neighbour. Algorithm 2 over the vertices alone ("none") still takes a
    # non-target first; without sequencing the free target goes first.
    from tamp_rearr.policy.action_selection import HeuristicActions

    ring = [(0.5 + 0.075 * np.cos(a), 0.075 * np.sin(a), 0.03, 0.05) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
    hm, segs = scene_of_discs([(0.5, 0.0, 0.025, 0.05)] + ring + [(0.3, 0.25, 0.025, 0.05)])
    goal_of = {**{i: None for i in range(9)}, 9: 0}
    goal_hm, goal_segs = scene_of_discs([(0.35, -0.2, 0.025, 0.05)])
    current = empty_graph(segs, goal_of)
    assert goal_of[sequence(current, empty_graph(goal_segs)).chosen] is None
    values = {s.index: HeuristicActions().object_value(hm, None, s) for s in segs}
    assert values[9] > max(values[i] for i in range(9))  # the free one rates above the boxed-in ones
    assert rank_by_action_value(current, values).chosen == 9
    # An object at its goal is not a candidate, whatever its value.
    at_goal = empty_graph(segs, goal_of, at_goal={9})
    assert rank_by_action_value(at_goal, values).chosen != 9 and 9 not in rank_by_action_value(at_goal, values).scores


def _screwdriver(cx, cy, handle_at: int):
    """A 20 cm screwdriver along x centred on (cx, cy): a 6 x 3 cm handle at one end (+1 or
    -1), a 14 x 0.8 cm shaft, as the heightmap sees it (the handle's cells outnumber the shaft's)."""
    h, w = GRID.shape
    x, y = GRID.to_world(*np.mgrid[0:h, 0:w])
    u = (x - cx) * handle_at
    handle = (u >= 0.04) & (u <= 0.10) & (np.abs(y - cy) <= 0.015)
    shaft = (u >= -0.10) & (u < 0.04) & (np.abs(y - cy) <= 0.004)
    hm = Heightmap(GRID, np.full((h, w, 3), 180, np.uint8), np.where(handle | shaft, 0.03, 0.0).astype(np.float32),
                   np.zeros((h, w), np.int32))
    return describe(0, handle | shaft, hm)


def test_an_object_set_down_end_for_end_at_its_goal_is_at_its_goal():
    # Table 3, 20 objects, accessibility graph, episode 3 at 1baf4ae: a Phillips screwdriver at
    # its goal, turned end for end, was taken up again and again: its centroid, weighed by the
    # handle, lay 6 cm from the goal image's.
    goal = _screwdriver(0.45, 0.0, +1)
    flipped = _screwdriver(0.45, 0.0, -1)
    assert np.hypot(*np.subtract(flipped.world_xy, goal.world_xy)) > 2 * AT_GOAL_TOLERANCE  # by centroids: off
    assert at_its_goal(flipped, goal, GRID) and at_its_goal(_screwdriver(0.46, 0.0, +1), goal, GRID)
    assert not at_its_goal(_screwdriver(0.48, 0.0, -1), goal, GRID)  # 3 cm along: off either way
    assert not at_its_goal(_screwdriver(0.45, 0.03, +1), goal, GRID)


def test_next_object_from_images_alone(generators):
    gen = generators("table2_3to7_selective")
    ep = gen.generate(11)
    decision = next_object(ep.initial, ep.goal, GRID, OracleSegmenter(), "accessibility")
    assert decision.chosen is not None and decision.mask.sum() > 50
    names = {gen.world.objects[n].label: n for n in ep.spec.objects}
    chosen = next(s for s in decision.current_segments if s.index == decision.chosen)
    assert names[chosen.label] in ep.spec.objects
    # Non-targets remain on the table here, so sequencing starts with one of them.
    assert names[chosen.label] in ep.spec.non_targets
    # Without sequencing, the objects are ranked by the value given, and it must be given.
    with pytest.raises(ValueError, match="object_value"):
        next_object(ep.initial, ep.goal, GRID, OracleSegmenter(), "unsequenced")
    by_size = next_object(ep.initial, ep.goal, GRID, OracleSegmenter(), "unsequenced",
                          object_value=lambda hm, seg: float(seg.mask.sum()))
    largest = max(by_size.current_segments, key=lambda s: s.mask.sum())
    assert by_size.chosen == largest.index and by_size.current_graph.number_of_edges() == 0


def test_the_unsequenced_agent_ranks_the_objects_by_its_action_selectors_values(generators):
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.policy.agent import SelectiveRearrangementAgent

    def agent(graph):
        sc = scenario_from_dict({"name": "t", "policy": "agent", "sequencing": {"scene_graph": graph}})
        return SelectiveRearrangementAgent(sc, placer=object(), similarity=lambda a, b: 0.0)

    ep = generators("table2_3to7_selective").generate(11)
    assert agent("accessibility")._object_value(ep.initial) is None  # Algorithm 2 needs none
    unsequenced = agent("unsequenced")
    decision = next_object(ep.initial, ep.goal, unsequenced.grid, OracleSegmenter(), "unsequenced",
                           object_value=unsequenced._object_value(ep.initial))
    assert set(decision.scores) == {s.index for s in decision.current_segments} - decision.at_goal
    assert set(decision.scores.values()) <= {0.0, 0.5, 1.0}  # the heuristic's grasp ratings
    assert decision.scores[decision.chosen] == max(decision.scores.values())
