"""Heightmaps, segmentation and goal matching on rendered scenes."""

import numpy as np
import pytest

from tamp_rearr.config import WorldConfig
from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
from tamp_rearr.perception.matching import match_to_goal
from tamp_rearr.perception.segmentation import DepthSegmenter, OracleSegmenter, match_instances

GRID = HeightmapGrid.for_world(WorldConfig())


def test_grid_round_trip_within_one_cell():
    rng = np.random.default_rng(0)
    h, w = GRID.shape
    assert (h, w) == (300, 225)  # 0.6 m x 0.45 m at 2 mm
    rows, cols = rng.integers(0, h, 500), rng.integers(0, w, 500)
    x, y = GRID.to_world(rows, cols)
    r2, c2 = GRID.to_cell(x, y)
    assert np.array_equal(r2, rows) and np.array_equal(c2, cols)
    px, py = rng.uniform(*GRID.x_range, 500), rng.uniform(*GRID.y_range, 500)
    r, c = GRID.to_cell(px, py)
    bx, by = GRID.to_world(r, c)
    assert np.all(np.hypot(bx - px, by - py) <= GRID.resolution * np.sqrt(2) / 2 + 1e-12)


@pytest.fixture(scope="module")
def scene(generators):
    gen = generators("table2_3to7_selective")
    ep = gen.generate(7)
    return gen, ep, make_heightmap(ep.initial, GRID), make_heightmap(ep.goal, GRID)


def test_heightmap_heights_match_the_objects(scene):
    gen, ep, hm, _ = scene
    for name, pose in ep.spec.initial_poses.items():
        model = gen.models[name]
        # Look around the centre of mass (a screwdriver's origin is on its thin shaft).
        cx, cy = model.com[0], model.com[1]
        x = pose.x + np.cos(pose.yaw) * cx - np.sin(pose.yaw) * cy
        y = pose.y + np.sin(pose.yaw) * cx + np.cos(pose.yaw) * cy
        r, c = GRID.to_cell(x, y)
        window = hm.height[max(r - 5, 0):r + 6, max(c - 5, 0):c + 6]
        assert window.max() == pytest.approx(model.height, abs=0.008), name
    assert np.isfinite(hm.height).all() and hm.height.min() >= 0.0


def test_oracle_segmentation_finds_every_object(scene):
    gen, ep, hm, _ = scene
    segments = OracleSegmenter().segment(hm)
    labels = {s.label for s in segments}
    assert labels == {gen.world.objects[n].label for n in ep.spec.objects}


def test_depth_segmentation_recovers_a_spread_scene(scene):
    gen, ep, hm, _ = scene
    truth = OracleSegmenter().segment(hm)
    mean_iou, recall, _ = match_instances(DepthSegmenter().segment(hm), truth)
    assert recall >= 0.8 and mean_iou >= 0.7


def test_goal_matching_tells_targets_from_non_targets(scene):
    gen, ep, hm, goal_hm = scene
    seg = OracleSegmenter()
    current, goal = seg.segment(hm), seg.segment(goal_hm)
    name = {gen.world.objects[n].label: n for n in ep.spec.objects}
    matching = match_to_goal(current, goal)
    goal_name = {g.index: name[g.label] for g in goal}
    for s in current:
        g = matching.goal_of[s.index]
        if name[s.label] in ep.spec.targets:
            assert g is not None and goal_name[g] == name[s.label]
        else:
            assert g is None, f"{name[s.label]} is not in the goal"


def test_goal_matching_keeps_a_target_seen_from_the_side_near_the_edge_of_view(generators):
    # Episode 15 of table2_3to7: the potted meat can starts near the edge of the camera's
    # view, which shows its blue label where the goal image shows its grey lid; its one
    # plausible pair cost just over MAX_COST and it was binned as "not in the goal".
    gen = generators("table2_3to7")
    ep = gen.generate(15)
    seg = OracleSegmenter()
    current, goal = seg.segment(make_heightmap(ep.initial, GRID)), seg.segment(make_heightmap(ep.goal, GRID))
    name = {gen.world.objects[n].label: n for n in ep.spec.objects}
    goal_name = {g.index: name[g.label] for g in goal}
    matching = match_to_goal(current, goal)
    for s in current:
        assert goal_name.get(matching.goal_of[s.index]) == name[s.label], name[s.label]


def _patch(index, row, col, hist, height, color):
    """A 12 x 12 cell segment with a hue histogram over 8 bins (`hist`: bin -> weight)."""
    from tamp_rearr.perception.segmentation import Segment

    mask = np.zeros((100, 100), bool)
    mask[row - 6:row + 6, col - 6:col + 6] = True
    h = np.zeros(8, np.float32)
    for k, v in hist.items():
        h[k] = v
    return Segment(index=index, mask=mask, area=int(mask.sum()), centroid=(row, col),
                   world_xy=(row * 0.002, col * 0.002), max_height=height, mean_height=0.8 * height,
                   axes=(0.03, 0.024), angle=0.0, color_hist=h / h.sum(), mean_color=color)


def test_goal_matching_keeps_a_remembered_object_that_now_looks_different():
    goal = [_patch(0, 20, 20, {0: 1}, 0.08, (200, 40, 40)), _patch(1, 70, 70, {4: 1}, 0.05, (40, 40, 200))]
    # The target, moved and seen from another side (placed turned), now costs its true pair
    # more than MAX_COST; a non-target of a similar colour keeps it from standing out.
    target = _patch(0, 50, 20, {0: 0.45, 2: 0.55}, 0.08, (170, 90, 60))
    other_target = _patch(1, 70, 70, {4: 1}, 0.05, (40, 40, 200))
    lookalike = _patch(2, 85, 40, {2: 0.6, 0: 0.4}, 0.07, (160, 100, 60))
    stranger = _patch(3, 20, 80, {6: 1}, 0.03, (30, 200, 30))  # nothing like goal object 0
    current = [target, other_target, lookalike, stranger]
    plain = match_to_goal(current, goal)
    assert plain.goal_of == {0: None, 1: 1, 2: None, 3: None} and not plain.tracked
    # Remembered on the target (where it was placed): it keeps its goal object.
    kept = match_to_goal(current, goal, remembered={0: (52, 23)})
    assert kept.goal_of == {0: 0, 1: 1, 2: None, 3: None} and kept.tracked == {0}
    # A remembered spot now under an object that looks nothing like it gives it nothing, and
    # a goal object that the appearance matching already paired is not taken away.
    assert match_to_goal(current, goal, remembered={0: (20, 80)}).goal_of[3] is None
    assert match_to_goal(current, goal, remembered={1: (52, 23)}).goal_of == plain.goal_of
