"""Q-network training: the gantry hand's primitives, mirrored actions, and a resumable run."""

import json
from pathlib import Path

import numpy as np
import pytest

from tamp_rearr.config import load_scenario
from tamp_rearr.policy.qnet import NUM_ROTATIONS, grasp_angles, push_angles
from tamp_rearr.sim.env import Action
from tamp_rearr.train.qnet import flip_action

SMALL = """
name: qnet_small
seed: 3
episodes: 10
step_budget: 10
objects: {source: builtin, split: all, include: [tomato_soup_can, gelatin_box, foam_brick]}
episode: {initial_objects: [3, 3], goal_objects: [1, 1], selective: true}
"""


@pytest.fixture(scope="module")
def small_scenario(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "small.yaml"
    path.write_text(SMALL)
    return path


@pytest.fixture(scope="module")
def hand_env(small_scenario):
    from tamp_rearr.sim.hand_env import HandEnv

    return HandEnv(load_scenario(small_scenario))


def test_the_gantry_hand_lifts_a_can_and_closes_on_nothing_above_bare_table(hand_env):
    env = hand_env
    env.reset(0)
    world, models = env.world, env.generator.models
    can = world.planar_pose("tomato_soup_can")
    top = can.z + models["tomato_soup_can"].height
    record = env.execute(Action("GRASP", can.x, can.y, top - 0.03, 0.3))
    assert record.success and env.holding, record.reason
    assert world.pose("tomato_soup_can").translation()[2] > 0.05  # in the air, between the jaws
    env.execute(Action("DISCARD"))
    assert "tomato_soup_can" not in env.objects_left() and not env.holding
    empty = env.execute(Action("GRASP", 0.30, 0.25, 0.02, 0.0))  # a corner of bare table
    assert not empty.success and not env.holding


def test_a_push_into_an_object_changes_the_depth_image(hand_env):
    env = hand_env
    env.reset(1)
    p = env.world.planar_pose("gelatin_box")
    others = [env.world.planar_pose(n) for n in env.objects_left() if n != "gelatin_box"]

    def clearance(theta):  # of the push's start, 8 cm behind the box, from the other objects
        sx, sy = p.x - 0.08 * np.cos(theta), p.y - 0.08 * np.sin(theta)
        return min(np.hypot(o.x - sx, o.y - sy) for o in others)

    theta = max(np.arange(4) * np.pi / 2, key=clearance)
    record = env.execute(Action("PUSH", p.x - 0.08 * np.cos(theta), p.y - 0.08 * np.sin(theta), 0.0, theta))
    assert record.success and record.depth_changed_pixels >= env.scenario.motion.push_changed_pixels, record.reason
    after = env.world.planar_pose("gelatin_box")
    assert (after.x - p.x) * np.cos(theta) + (after.y - p.y) * np.sin(theta) > 0.01  # moved along the push


TALL = SMALL.replace("qnet_small", "qnet_tall").replace("tomato_soup_can, gelatin_box, foam_brick",
                                                       "mustard_bottle, foam_brick") \
    .replace("initial_objects: [3, 3]", "initial_objects: [2, 2]")


def test_the_gantry_hand_comes_down_above_a_tall_neighbour_not_into_it(tmp_path):
    """The hand is set (kinematically) above what stands near the action before the simulated
    descent: a grasp beside a standing bottle taller than the hover height leaves it standing."""
    from tamp_rearr.sim.hand_env import HandEnv
    from tamp_rearr.types import PlanarPose

    path = tmp_path / "tall.yaml"
    path.write_text(TALL)
    env = HandEnv(load_scenario(path))
    env.reset(0)
    world, models = env.world, env.generator.models
    world.set_pose("mustard_bottle", PlanarPose(0.45, 0.0, 0.0, 0.0))
    world.set_pose("foam_brick", PlanarPose(0.45, 0.12, 0.0, 0.0))
    world.advance(0.3)
    brick = world.planar_pose("foam_brick")
    top = brick.z + models["foam_brick"].height
    # The hover height (grasp + approach) is below the bottle's top, 12 cm away.
    assert top - 0.02 + env.scenario.motion.approach_height < models["mustard_bottle"].height
    for action in (Action("GRASP", brick.x, brick.y, top - 0.02, 0.0), Action("DISCARD"),  # the hand across to it
                   Action("PUSH", 0.45, 0.12, 0.0, np.pi / 2)):  # a push away from it, starting near it
        env.execute(action)
        # Set down at the hover height, the hand would knock it over (measured: 90 degrees).
        assert world.tilt("mustard_bottle") < 0.2, action.kind


@pytest.mark.parametrize("kind", ["GRASP", "PUSH"])
def test_a_mirrored_action_is_the_mirror_of_the_action(kind):
    angles = grasp_angles() if kind == "GRASP" else push_angles()
    period = np.pi if kind == "GRASP" else 2 * np.pi
    h, w = 150, 112
    for r in range(NUM_ROTATIONS):
        a = angles[r]
        rr, row, col = flip_action(kind, r, 10, 20, (h, w), True, False)
        s = (angles[rr] + a) % period
        assert (row, col) == (h - 11, 20) and (np.isclose(s, 0.0) or np.isclose(s, period))  # y mirrored: -a
        rc, row, col = flip_action(kind, r, 10, 20, (h, w), False, True)
        d = (angles[rc] - (np.pi - a)) % period
        assert (row, col) == (10, w - 21) and (np.isclose(d, 0.0) or np.isclose(d, period))  # x mirrored: pi - a
        assert flip_action(kind, *flip_action(kind, r, 10, 20, (h, w), True, True), (h, w), True, True) == (r, 10, 20)


def test_training_checkpoints_exports_and_resumes(small_scenario, tmp_path):
    from tamp_rearr.policy.qnet import load_qnet
    from tamp_rearr.train.qnet import QTrainConfig, QTrainer

    cfg = QTrainConfig(iterations=3, scenario=str(small_scenario), out_dir=str(tmp_path / "run"),
                       models_dir=str(tmp_path / "models"), checkpoint_every=3, epsilon_start=1.0)
    first = QTrainer(cfg, log=lambda line: None)
    first.run()
    assert (tmp_path / "run" / "checkpoint.pt").is_file()
    for name in ("qnet.pt", "qnet.json", "qnet.png"):
        assert (tmp_path / "models" / name).is_file()
    card = json.loads((tmp_path / "models" / "qnet.json").read_text())
    assert card["training"]["discount"] == 0.2 and card["metrics"]["iterations"] == 3
    lines = []
    cfg.iterations = 5
    second = QTrainer(cfg, log=lines.append)
    assert second.iteration == 3 and len(second.history) == 3 and any("resumed" in line for line in lines)
    second.run()
    assert second.iteration == 5 and [r["iteration"] for r in second.history] == list(range(5))
    # every labelled transition is in the replay memory with its input on disk
    assert all((tmp_path / "run" / "replay" / f"{t.index:06d}.npz").is_file() for t in second.replay)
    assert all(np.isfinite(t.label) for t in second.replay)
    load_qnet(tmp_path / "models" / "qnet.pt")
    # The checkpoint alone (its replay inputs lost): training resumes with an empty replay.
    import shutil

    shutil.rmtree(tmp_path / "run" / "replay")
    lines.clear()
    cfg.iterations = 6
    third = QTrainer(cfg, log=lines.append)
    assert third.iteration == 5 and third.replay == [] and any("left out of the replay" in line for line in lines)
    third.run()
    assert third.iteration == 6 and len(third.replay) == 1


TRAINED_OBJECTS = SMALL.replace("qnet_small", "qnet_trained").replace("gelatin_box", "rubiks_cube")


@pytest.mark.skipif(not (Path(__file__).resolve().parents[1] / "models" / "qnet.pt").is_file(),
                    reason="models/qnet.pt not trained yet")
def test_the_shipped_q_network_grasps_each_object_of_a_simple_scene(tmp_path):
    """The shipped weights, masked to each object in turn (objects of the training split),
    choose a grasp that holds. (The unseen gelatin box, 73 mm across for an 80 mm jaw, is one
    it does not yet grasp: docs/results.md.)"""
    from tamp_rearr.sim.hand_env import HandEnv
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
    from tamp_rearr.perception.segmentation import OracleSegmenter
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions
    from tamp_rearr.policy.nets import coarse_grid
    from tamp_rearr.policy.qnet import load_qnet

    (tmp_path / "trained.yaml").write_text(TRAINED_OBJECTS)
    env = HandEnv(load_scenario(tmp_path / "trained.yaml"))
    grid = HeightmapGrid.for_world(env.scenario.world)
    selector = QMapActions(load_qnet(Path(__file__).resolve().parents[1] / "models" / "qnet.pt"), coarse_grid(grid))
    held = 0
    for name in ("tomato_soup_can", "rubiks_cube", "foam_brick"):
        env.reset(2)
        obs = env.observe()
        hm = make_heightmap(obs, grid)
        label = int(env.world.objects[name].label)
        (seg,) = [s for s in OracleSegmenter().segment(hm) if s.label == label]
        action, why = selector.decide(hm, make_heightmap(obs, selector.net_grid), seg, ObjectHistory(), force="GRASP")
        assert action.kind == "GRASP" and np.hypot(action.x - seg.world_xy[0], action.y - seg.world_xy[1]) < 0.06
        record = env.execute(Action("GRASP", action.x, action.y, action.z, action.theta))
        held += record.success
        if env.holding:
            env.execute(Action("DISCARD"))
    assert held >= 2, f"{held} of 3 grasps held"


FRUIT = SMALL.replace("qnet_small", "qnet_fruit").replace("tomato_soup_can, gelatin_box, foam_brick", "apple") \
    .replace("initial_objects: [3, 3]", "initial_objects: [1, 1]").replace("selective: true", "selective: false")


def test_training_grasps_at_the_height_the_deployed_selector_grasps_at(tmp_path):
    """The Q-values learned must be those of the grasps the agent makes: a training grasp of
    a round fruit is raised above its middle by the same rule as the Q-map selector's."""
    from tamp_rearr.perception.heightmap import make_heightmap
    from tamp_rearr.perception.segmentation import OracleSegmenter
    from tamp_rearr.policy.heuristic_actions import Proposal, q_grasp_z
    from tamp_rearr.policy.qnet import grasp_height
    from tamp_rearr.train.qnet import QTrainConfig, QTrainer

    path = tmp_path / "fruit.yaml"
    path.write_text(FRUIT)
    trainer = QTrainer(QTrainConfig(iterations=1, scenario=str(path), out_dir=str(tmp_path / "run"),
                                    models_dir=str(tmp_path / "models")), log=lambda line: None)
    trainer._new_scene()
    hm, _ = trainer._observe()
    p = trainer.env.world.planar_pose("apple")  # the test may look
    row, col = (int(v) for v in trainer.grid.to_cell(p.x, p.y))
    raw = grasp_height(hm.height, row, col, trainer.grid.resolution)
    executed = []
    trainer.env.execute = lambda action, decision=None: executed.append(action) or type(
        "R", (), {"success": False, "reason": "recorded"})()
    trainer._execute("GRASP", 0, row, col, hm.height)
    x, y = trainer.grid.to_world(row, col)
    fine = make_heightmap(trainer._obs, trainer.fine_grid)
    apple = OracleSegmenter().segment(fine)[0]
    deployed = q_grasp_z(fine, apple.mask, Proposal("GRASP", float(x), float(y), raw, float(grasp_angles()[0]), ""))
    assert executed[0].z == pytest.approx(deployed)
    assert deployed > raw + 0.005  # raised above the fruit's middle, not pinched at its widest
