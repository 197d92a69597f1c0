"""Episode generation: each Table 2 setting, swaps, selectivity, clutter, determinism."""

import numpy as np
import pytest

from conftest import SCENARIOS
from tamp_rearr.sim.clutter import CLUTTER_THRESHOLD
from tamp_rearr.sim.episode import MIN_DISPLACEMENT, load_episode, save_episode
from tamp_rearr.sim.footprint import overlap, place

TABLE2 = ["table2_3to7", "table2_3to7_swap", "table2_3to7_selective", "table2_3to7_selective_swap",
          "table2_16to20_clutter_selective", "table2_16to20_clutter_selective_swap"]


def footprint(gen, name, pose):
    return place(gen.models[name].footprint, pose.x, pose.y, pose.yaw)


def covered_goals(gen, spec):
    return {(t, n) for t, g in spec.goal_poses.items() for n, p in spec.initial_poses.items()
            if n != t and overlap(footprint(gen, t, g), footprint(gen, n, p))}


@pytest.mark.parametrize("name", TABLE2)
def test_each_table2_setting_generates_as_specified(generators, name):
    gen = generators(name)
    cfg = gen.scenario.episode
    ep = gen.generate(0)
    s = ep.spec
    n, m = len(s.objects), len(s.targets)
    assert cfg.initial_objects[0] <= n <= cfg.initial_objects[1]
    assert set(s.targets) <= set(s.objects)
    if cfg.selective:
        assert cfg.goal_objects[0] <= m < n
    else:
        assert m == n
    # Clutter as the paper's coefficient judges it.
    assert (s.clutter_initial >= CLUTTER_THRESHOLD) == cfg.clutter
    # Swap: some goal footprint is covered at the start, by another object; else none is.
    covered = covered_goals(gen, s)
    assert bool(covered) == cfg.swap
    assert set(map(tuple, s.swaps)) == covered
    wx, wy = gen.scenario.world.workspace_x, gen.scenario.world.workspace_y
    for t in s.targets:
        g, p = s.goal_poses[t], s.initial_poses[t]
        assert np.hypot(g.x - p.x, g.y - p.y) > MIN_DISPLACEMENT - 0.01  # settling may shift a little
        assert wx[0] <= g.x <= wx[1] and wy[0] <= g.y <= wy[1]
    # Images: the goal shows the targets only; the start shows every object.
    labels = {name: gen.world.objects[name].label for name in s.objects}
    goal_seen, start_seen = set(np.unique(ep.goal.label)), set(np.unique(ep.initial.label))
    assert all(labels[t] in goal_seen for t in s.targets)
    assert not any(labels[o] in goal_seen for o in s.non_targets)
    assert sum(labels[o] in start_seen for o in s.objects) >= n - 1  # one may hide under another
    assert ep.initial.rgb.shape == (480, 640, 3) and ep.initial.depth.dtype == np.float32


def test_swap_goal_is_occupied_in_the_initial_image(generators):
    gen = generators("table2_3to7_swap")
    ep = gen.generate(3)
    target, occupant = ep.spec.swaps[0]
    goal = ep.spec.goal_poses[target]
    # Project the covered goal's footprint into the initial image: the occupant is seen there.
    poly = footprint(gen, target, goal)
    X_CW = np.linalg.inv(ep.initial.X_WC)
    pts = np.c_[poly, np.zeros(len(poly)), np.ones(len(poly))] @ X_CW.T
    uv = (ep.initial.K @ pts[:, :3].T).T
    uv = (uv[:, :2] / uv[:, 2:]).astype(np.int32)
    import cv2

    mask = np.zeros(ep.initial.label.shape, np.uint8)
    cv2.fillConvexPoly(mask, uv, 1)
    assert np.any(ep.initial.label[mask.astype(bool)] == gen.world.objects[occupant].label)


def test_same_seed_same_episode_bit_for_bit(generators):
    from tamp_rearr.sim.episode import EpisodeGenerator

    gen = generators("table2_3to7_selective_swap")
    gen.generate(0)  # history in the world must not matter
    a = gen.generate(1)
    b = EpisodeGenerator(gen.scenario, pool=gen.pool).generate(1)
    assert a.spec.to_json() == b.spec.to_json()
    for x, y in ((a.goal, b.goal), (a.initial, b.initial)):
        assert np.array_equal(x.rgb, y.rgb) and np.array_equal(x.depth, y.depth)
    c = gen.generate(2)
    assert c.spec.to_json() != a.spec.to_json()


def test_saved_episode_round_trips(generators, tmp_path):
    gen = generators("quickstart")
    ep = gen.generate(0)
    folder = save_episode(ep, tmp_path / "ep")
    assert (folder / "preview.png").is_file() and (folder / "goal_rgb.png").is_file()
    back = load_episode(folder)
    assert back.spec == ep.spec
    assert np.array_equal(back.initial.depth, ep.initial.depth)


def test_table3_twenty_objects_generate_with_goals_drawn_over_the_starting_places(generators):
    # 10 goal spots clear of 20 cluttered footprints do not fit the workspace; with swap "any"
    # the goals may fall on starting places, and every covered goal is recorded as a swap.
    gen = generators("table3_20objects")
    assert gen.scenario.episode.swap == "any"
    s = gen.generate(0).spec
    assert len(s.objects) == 20 and len(s.targets) == 10
    assert set(map(tuple, s.swaps)) == covered_goals(gen, s)
    for t in s.targets:  # goals still keep clear of each other
        assert not any(overlap(footprint(gen, t, s.goal_poses[t]), footprint(gen, u, s.goal_poses[u]))
                       for u in s.targets if u != t)


def test_the_step_log_says_which_object_a_step_knocked_over():
    # A standing mustard bottle knocked over lies wider than the jaw: the step log names it.
    from types import SimpleNamespace

    from pydrake.math import RigidTransform, RollPitchYaw

    from tamp_rearr.config import load_scenario
    from tamp_rearr.sim.env import SimEnv

    env = SimEnv(load_scenario(SCENARIOS / "quickstart.yaml"))
    env.reset(0)
    before, centres, tilts = env._poses(), env._centres(), env._tilts()
    assert env._events(before, centres, SimpleNamespace(reason="pushed"), None, tilts) == []
    name = sorted(env.episode.spec.objects)[0]
    world = env.world
    p = world.pose(name).translation()
    world.plant.SetFreeBodyPose(world.plant_context, world.objects[name].body,
                                RigidTransform(RollPitchYaw(np.pi / 2, 0.0, 0.0), [p[0], p[1], 0.05]))
    assert env._events(before, centres, SimpleNamespace(reason="pushed"), None, tilts) == [f"{name} toppled over"]
