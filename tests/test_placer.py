"""The placer: its geometry (rotations, correlation, labels), its errors, and the shipped
weights on rendered scenes (placement near the truth, BIN for an object absent from the goal,
BUFFER when the goal spot is occupied)."""

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from tamp_rearr.errors import AssetError
from tamp_rearr.graphs.sequencing import MODELS
from tamp_rearr.policy.placer import (NUM_ROTATIONS, cross_correlate, feature_grid, load_placer, rotate_crops,
                                      rotation_angles)
from tamp_rearr.types import PlanarPose

SHIPPED = MODELS / "placer.pt"
needs_weights = pytest.mark.skipif(not SHIPPED.is_file(), reason=f"{SHIPPED} not trained yet")


def test_rotating_a_crop_turns_its_content_counter_clockwise_in_the_world():
    crop = torch.zeros(1, 1, 72, 72)
    crop[0, 0, 36, 46] = 1.0  # 10 cells along +x (columns) from the centre
    out = rotate_crops(crop, torch.tensor([np.pi / 2]))[0, 0]
    row, col = np.unravel_index(int(out.argmax()), out.shape)
    assert abs((row - 24) - 10) <= 1 and abs(col - 24) <= 1  # now 10 cells along +y (rows)


def test_fft_cross_correlation_equals_convolution_with_centred_template():
    g = torch.randn(2, 3, 20, 17)
    t = torch.randn(2, 4, 3, 8, 8)
    ref = torch.stack([F.conv2d(g[i:i + 1], t[i], padding=4)[0, :, :20, :17] for i in range(2)])
    assert torch.allclose(cross_correlate(g, t), ref, atol=1e-3)


def test_an_untrained_placer_already_finds_an_object_that_looks_the_same_in_the_goal():
    # The similarity is a mean squared feature difference with the raw RGB-D channels among
    # the features: before any training it is the raw match, and a template cut from the goal
    # itself (a cuboid "object" on a textured table) peaks where it was cut, unturned.
    from tamp_rearr.policy.placer import CROP_STORE, FEATURE_STRIDE, PlacerNet, crop_around

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    goal = rng.normal(0.0, 0.3, (4, 112, 150)).astype(np.float32)
    goal[3] = 0.0
    goal[:3, 60:76, 90:100] = rng.normal(1.0, 0.5, (3, 16, 10))
    goal[3, 60:76, 90:100] = 0.5  # 5 cm tall
    mask = np.zeros((1, 112, 150), np.float32)
    mask[0, 60:76, 90:100] = 1.0
    crop = crop_around(np.concatenate([goal, mask]), 68, 95, CROP_STORE)
    net = PlacerNet().eval()
    with torch.no_grad():
        logits = net(torch.from_numpy(crop[None]), torch.from_numpy(goal[None]))[0]
    r, row, col = np.unravel_index(int(logits.argmax()), logits.shape)
    assert r == 0 and abs(row - 68 // FEATURE_STRIDE) <= 1 and abs(col - 95 // FEATURE_STRIDE) <= 1


def test_labels_cover_every_rotation_a_symmetric_object_allows():
    from tamp_rearr.assets.builtin_objects import builtin_library
    from tamp_rearr.perception.heightmap import HeightmapGrid
    from tamp_rearr.train.placer_data import label_for

    lib = builtin_library()
    fgrid = feature_grid(HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.004))
    start, goal = PlanarPose(0.4, 0.0, 0.0, 0.0), PlanarPose(0.55, 0.1, 0.0, np.pi / 2)
    by_symmetry = {m.symmetry: m for m in lib.values()}
    counts = {}
    for sym in (1, 2, 0):
        if sym in by_symmetry:
            pos = label_for(by_symmetry[sym], start, goal, (0.41, 0.0), fgrid)
            counts[sym] = int((pos[:, 0] >= 0).sum())
    assert counts.get(1, 1) == 1 and counts.get(2, 2) == 2 and counts.get(0, NUM_ROTATIONS) == NUM_ROTATIONS
    # A turn by pi/2 (bin 4) of a point 1 cm along +x from the centre lands 1 cm along +y of the goal.
    pos = label_for(by_symmetry[1], start, goal, (0.41, 0.0), fgrid)
    row, col = fgrid.to_cell(0.55, 0.11)
    assert tuple(pos[4]) == (row, col) and rotation_angles()[4] == pytest.approx(np.pi / 2)


def test_missing_or_corrupt_weights_name_the_file_and_the_command(tmp_path):
    with pytest.raises(AssetError, match="tamp-rearr train placer"):
        load_placer(tmp_path / "placer.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(AssetError, match=str(bad)):
        load_placer(bad)


# -- the shipped weights on rendered scenes ---------------------------------------------------

@pytest.fixture(scope="module")
def scene_world():
    from tamp_rearr.assets.builtin_objects import builtin_library
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.sim.world import World

    lib = builtin_library()
    sc = scenario_from_dict({"name": "placer_test"})
    return World(sc.world, [lib[n] for n in ("mustard_bottle", "sugar_box", "banana")]), sc


def _render(world, poses):
    world.reset()
    for name, p in poses.items():
        world.set_pose(name, PlanarPose(p[0], p[1], 0.0, p[2]))
    world.advance(0.4)
    return world.render()


def _decide(world, sc, current, goal, name):
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
    from tamp_rearr.perception.segmentation import MIN_HEIGHT, OracleSegmenter
    from tamp_rearr.policy.nets import coarse_grid, downsample_mask, heightmap_channels
    from tamp_rearr.policy.placer import CROP_STORE, crop_around

    placer = load_placer(SHIPPED)
    grid = HeightmapGrid.for_world(sc.world)
    net_grid = coarse_grid(grid)
    hm = make_heightmap(current, grid)
    seg = next(s for s in OracleSegmenter().segment(hm) if s.label == world.objects[name].label)
    net = make_heightmap(current, net_grid)
    mask = downsample_mask(seg.mask, 2, net_grid.shape)
    row, col = net_grid.to_cell(*seg.world_xy)
    stack = np.concatenate([heightmap_channels(net.color, net.height), mask[None].astype(np.float32)])
    goal_net = make_heightmap(goal, net_grid)
    occupied = (net.height > MIN_HEIGHT) & ~mask
    decision = placer.decide(crop_around(stack, int(row), int(col), CROP_STORE),
                             heightmap_channels(goal_net.color, goal_net.height), occupied, net_grid)
    return decision, seg


@needs_weights
def test_the_place_lands_near_the_goal_of_a_translated_and_turned_object(scene_world):
    world, sc = scene_world
    # The banana: no symmetry seen from above, so the turn is unambiguous.
    goal = _render(world, {"banana": (0.56, 0.14, 1.4)})
    goal_pose = world.planar_pose("banana")
    current = _render(world, {"banana": (0.38, -0.14, 0.2), "mustard_bottle": (0.60, -0.18, 0.5)})
    start = world.planar_pose("banana")
    decision, seg = _decide(world, sc, current, goal, "banana")
    assert decision.kind == "PLACE", decision.summary()
    # Where the grasp point (the segment's centre) lands when the object goes to its goal.
    turn = goal_pose.yaw - start.yaw
    c, s = np.cos(turn), np.sin(turn)
    off = np.subtract(seg.world_xy, (start.x, start.y))
    expect = np.array([goal_pose.x + c * off[0] - s * off[1], goal_pose.y + s * off[0] + c * off[1]])
    assert np.hypot(decision.x - expect[0], decision.y - expect[1]) < 0.03, (decision.summary(), expect)
    assert abs(np.angle(np.exp(1j * (decision.rotation - turn)))) <= np.radians(25), decision.summary()


@needs_weights
def test_an_object_absent_from_the_goal_goes_to_the_bin(scene_world):
    world, sc = scene_world
    goal = _render(world, {"mustard_bottle": (0.56, 0.14, 1.4)})
    current = _render(world, {"mustard_bottle": (0.38, -0.14, 0.2), "banana": (0.60, -0.18, 0.5)})
    decision, _ = _decide(world, sc, current, goal, "banana")
    assert decision.kind == "BIN", decision.summary()


@needs_weights
def test_an_occupied_goal_spot_is_a_buffer_decision_not_a_place_on_the_occupant(scene_world):
    world, sc = scene_world
    goal = _render(world, {"mustard_bottle": (0.56, 0.14, 1.4)})
    current = _render(world, {"mustard_bottle": (0.38, -0.14, 0.2), "sugar_box": (0.56, 0.14, 0.3)})
    decision, _ = _decide(world, sc, current, goal, "mustard_bottle")
    assert decision.kind == "BUFFER", decision.summary()
    assert decision.occupied_fraction > 0.15


@pytest.mark.slow
def test_training_from_generated_episodes_writes_loadable_weights_and_a_model_card(tmp_path):
    import json

    from tamp_rearr.train.placer import PlacerTrainConfig, train_placer

    cfg = PlacerTrainConfig(train_episodes=1, val_episodes=1, val_first=1, steps=4, eval_every=2,
                            episodes_per_batch=1, samples_per_episode=2, cache_dir=str(tmp_path / "data"),
                            checkpoint=str(tmp_path / "ckpt.pt"), out=str(tmp_path / "placer.pt"))
    card = train_placer(cfg, log=lambda line: None)
    assert (tmp_path / "data" / "episode_00000.npz").is_file()
    assert card["training_data"]["samples"] > 0 and len(card["history"]) == 2
    assert json.loads((tmp_path / "placer.json").read_text())["command"].startswith("tamp-rearr train placer")
    placer = load_placer(tmp_path / "placer.pt")
    assert 0.0 <= placer.threshold <= 1.0


class _MatchAt(torch.nn.Module):
    """Stands in for PlacerNet: the goal matches at one rotation and 8 mm cell only."""

    def __init__(self, rotation, row, col):
        super().__init__()
        self.at = (rotation, row, col)

    def forward(self, crop, goal):
        logits = torch.full((1, NUM_ROTATIONS, goal.shape[2] // 2, goal.shape[3] // 2), -10.0)
        logits[(0, *self.at)] = 10.0
        return logits


def test_a_goal_spot_taken_on_the_far_side_of_an_object_held_off_its_middle_is_a_swap():
    # A bowl held by its rim reaches 16 cm from the grasp point; the placer's occupancy check
    # cut its footprint at the template's 9.6 cm, called its goal free with an orange on the far
    # side, and the motion planner refused its placements there 40 times (Table 3, 20 objects,
    # no sequencing, episode 4 at 835c076).
    from types import SimpleNamespace

    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.perception.heightmap import Heightmap
    from tamp_rearr.policy.agent import SelectiveRearrangementAgent
    from tamp_rearr.policy.nets import downsample_mask
    from tamp_rearr.policy.placer import OCCUPIED_FRACTION, Placer

    sc = scenario_from_dict({"name": "t", "policy": "agent"})
    agent = SelectiveRearrangementAgent(sc, placer=object(), similarity=lambda a, b: 0.0)
    grid, net_grid = agent.grid, agent.net_grid
    gx, gy = grid.to_world(*np.indices(grid.shape))
    grasp = SimpleNamespace(x=0.40, y=0.15)  # on the rim, the bowl's middle 8 cm along +x
    bowl = np.hypot(gx - 0.48, gy - 0.15) <= 0.08
    goal_spot = np.hypot(gx - 0.48, gy + 0.12) <= 0.08  # the same, 27 cm along -y, unturned
    orange = np.hypot(gx - 0.528, gy + 0.12) <= 0.036  # on the goal spot, 4.8 cm past its middle

    def net_heightmap(cells):
        coarse = np.where(downsample_mask(cells, 2, net_grid.shape), 0.05, 0.0).astype(np.float32)
        return Heightmap(net_grid, np.zeros((*net_grid.shape, 3), np.uint8), coarse, np.zeros(net_grid.shape, np.int32))

    agent._goal_input = np.zeros((4, *net_grid.shape), np.float32)
    seg = SimpleNamespace(index=0, mask=bowl, world_xy=(0.48, 0.15))
    row, col = net_grid.to_cell(grasp.x, -0.12)
    agent.placer = Placer(_MatchAt(0, int(row) // 2, int(col) // 2))  # the TCP's place for the goal
    for scene, expected in ((bowl, "PLACE"), (bowl | orange, "BUFFER")):
        decision = agent._place_decision(net_heightmap(scene), seg, grasp, SimpleNamespace(mask=goal_spot), True)
        assert decision.kind == expected, decision.summary()
    assert decision.occupied_fraction > OCCUPIED_FRACTION
