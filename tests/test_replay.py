"""Seeing a plan: a recorded Meshcat replay that a browser opens offline with the robot, the
objects and the planned paths in it; decision overlays for each kind of step."""

import numpy as np
import pytest

from tamp_rearr.viz.browser import chromium

ONE_OBJECT = {"name": "replay_test", "seed": 3, "step_budget": 4, "policy": "oracle",
              "objects": {"split": "all", "include": ["foam_brick", "gelatin_box"]},
              "episode": {"initial_objects": [1, 1], "goal_objects": [1, 1], "selective": False, "swap": False,
                          "clutter": False}}


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    from tamp_rearr.config import scenario_from_dict
    from tamp_rearr.eval.runner import run_scenario

    out = tmp_path_factory.mktemp("replay")
    row = run_scenario(scenario_from_dict(ONE_OBJECT), 1, out, record=True)["episodes"][0]
    return out / "episode_0000" / "replay.html", row


@pytest.mark.slow
def test_a_recorded_episode_is_one_self_contained_html_file(replay):
    html, row = replay
    assert row["error"] is None and html.is_file()
    text = html.read_text()
    assert "MeshCat.Viewer" in text and "http://" not in text.split("<script", 1)[0]
    assert "set_animation" in text or "animation" in text


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="no chromium on PATH (Debian: apt-get install chromium)")
def test_headless_chromium_finds_the_robot_the_objects_and_the_plans_in_the_replay(replay):
    from tamp_rearr.viz.browser import scene_names

    html, _ = replay
    names = scene_names(html)
    assert "panda_link0" in names and "panda_hand" in names
    assert "foam_brick" in names or "gelatin_box" in names
    assert "bin_floor_visual" in names
    assert any(n.startswith("step_000") for n in names), "the planned paths are drawn"


def test_overlays_for_grasp_push_place_and_bin_steps():
    from tamp_rearr.perception.heightmap import Heightmap, HeightmapGrid
    from tamp_rearr.viz.overlays import action_overlay, placement_overlay

    grid = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    h, w = grid.shape
    hm = Heightmap(grid, np.full((h, w, 3), 120, np.uint8), np.zeros((h, w), np.float32), np.zeros((h, w), np.int32))
    before = action_overlay(hm, {"kind": "NONE"})
    for kind in ("GRASP", "PUSH"):
        img = action_overlay(hm, {"kind": kind, "x": 0.45, "y": 0.0, "theta": 0.3}, title=kind)
        assert img.shape == before.shape and (img != before).any()
    score = np.zeros((16, 75, 56), np.float32)
    score[3, 40, 30] = 1.0
    for kind in ("PLACE", "BIN", "BUFFER"):
        img = placement_overlay(hm, score, {"kind": kind, "x": 0.49, "y": 0.02, "rotation": 1.0,
                                            "similarity": 0.8, "cell": [3, 40, 30]}, title=kind)
        assert img.shape[:2] == (h * 3, w * 3)


def test_q_map_overlays_mark_the_chosen_action_where_it_is():
    from tamp_rearr.perception.heightmap import Heightmap, HeightmapGrid
    from tamp_rearr.policy.nets import coarse_grid
    from tamp_rearr.policy.qnet import select_action
    from tamp_rearr.viz.overlays import YELLOW, qmap_overlay

    grid = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    net_grid = coarse_grid(grid)
    h, w = grid.shape
    hm = Heightmap(grid, np.full((h, w, 3), 120, np.uint8), np.zeros((h, w), np.float32), np.zeros((h, w), np.int32))
    nh, nw = net_grid.shape
    push, grasp = np.zeros((16, nh, nw), np.float32), np.zeros((16, nh, nw), np.float32)
    grasp[5, 100, 30] = 2.0  # the chosen grasp
    push[2, 20, 80] = 1.0
    choice = select_action(push, grasp, None, np.full((nh, nw), 0.05), net_grid)
    assert choice.kind == "GRASP"
    scale = 3
    for kind in ("GRASP", "PUSH"):
        img = qmap_overlay(hm, choice, kind, net_grid, scale=scale, title=kind)
        assert img.shape[:2] == (h * scale, w * scale)
    img = qmap_overlay(hm, choice, "GRASP", net_grid, scale=scale)
    row, col = grid.to_cell(choice.x, choice.y)
    ring = img[int(row * scale) - 10:int(row * scale) + 12, int(col * scale) - 10:int(col * scale) + 12]
    assert (ring == np.array(YELLOW, np.uint8)).all(axis=2).any(), "the chosen grasp is marked yellow at its cell"
