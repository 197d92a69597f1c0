import numpy as np
import pytest

from tamp_rearr.config import WorldConfig
from tamp_rearr.sim.episode import EpisodeSpec
from tamp_rearr.sim.metrics import evaluate, in_bin, yaw_error
from tamp_rearr.types import PlanarPose

WORLD = WorldConfig()
BIN = PlanarPose(WORLD.bin_center[0], WORLD.bin_center[1], 0.03, 0.0)


def test_yaw_error_respects_symmetry():
    assert yaw_error(0.1, -0.1, 1) == pytest.approx(0.2)
    assert yaw_error(np.pi + 0.05, 0.0, 1) == pytest.approx(np.pi - 0.05)
    assert yaw_error(np.pi + 0.05, 0.0, 2) == pytest.approx(0.05)  # a box turned half round
    assert yaw_error(np.pi / 2 + 0.05, 0.0, 4) == pytest.approx(0.05)
    assert yaw_error(2.0, 0.0, 0) == 0.0  # an upright can


def spec():
    goals = {"a": PlanarPose(0.4, 0.0, 0.0, 0.0), "b": PlanarPose(0.5, 0.1, 0.0, 1.0)}
    return EpisodeSpec("t", 0, 0, ("a", "b", "c"), ("a", "b"), goals, {}, (), 1.0, 0.5, 1)


def test_completion_needs_targets_home_and_the_rest_in_the_bin():
    sym = {"a": 1, "b": 2, "c": 1}
    final = {"a": PlanarPose(0.41, 0.0, 0.0, 0.1), "b": PlanarPose(0.5, 0.13, 0.0, 1.0 + np.pi), "c": BIN}
    r = evaluate(spec(), final, sym, WORLD, planning_steps=7)
    assert r.completed and r.planning_steps == 7
    assert r.position_error_cm == pytest.approx((1.0 + 3.0) / 2)
    assert r.rotation_error_deg == pytest.approx(np.degrees(0.1) / 2)
    left_on_table = {**final, "c": PlanarPose(0.6, 0.0, 0.0, 0.0)}
    assert not evaluate(spec(), left_on_table, sym, WORLD, 7).completed
    too_far = {**final, "a": PlanarPose(0.46, 0.0, 0.0, 0.0)}
    assert not evaluate(spec(), too_far, sym, WORLD, 7).completed
    target_binned = {**final, "a": BIN}
    assert not evaluate(spec(), target_binned, sym, WORLD, 7).completed


def test_in_bin():
    assert in_bin(BIN, WORLD)
    assert not in_bin(PlanarPose(0.45, 0.0, 0.0, 0.0), WORLD)


def test_the_in_bin_test_reads_where_an_object_is_centred_not_where_its_frame_is():
    # A non-target on its side against the bin's wall: its frame's origin (on its underside)
    # past the wall, its centre inside. Scored from the centre, it is in the bin.
    sym = {"a": 1, "b": 2, "c": 1}
    wall = WORLD.bin_center[1] - WORLD.bin_size[1] / 2
    final = {"a": PlanarPose(0.4, 0.0, 0.0, 0.0), "b": PlanarPose(0.5, 0.1, 0.0, 1.0),
             "c": PlanarPose(0.45, wall - 0.001, 0.025, 0.0)}
    assert not evaluate(spec(), final, sym, WORLD, 7).completed
    centres = {**final, "c": PlanarPose(0.45, wall + 0.015, 0.025, 0.0)}
    r = evaluate(spec(), final, sym, WORLD, 7, centres)
    assert r.completed and r.objects[2].in_bin


def test_a_target_lying_toppled_at_its_goal_is_marked_though_the_planar_test_counts_it():
    # The paper's completion is planar: a bottle on its side within 5 cm of its goal is home.
    # The outcome says it lies toppled, so the benchmark can list such completions.
    sym = {"a": 1, "b": 2, "c": 1}
    final = {"a": PlanarPose(0.41, 0.0, 0.0, 0.1), "b": PlanarPose(0.5, 0.1, 0.0, 1.0), "c": BIN}
    r = evaluate(spec(), final, sym, WORLD, 5, tilts={"a": np.radians(88.0), "b": np.radians(3.0), "c": 1.2})
    assert r.completed
    assert [o.toppled for o in r.objects] == [True, False, None]
    assert evaluate(spec(), final, sym, WORLD, 5).objects[0].toppled is None  # tilts not given: not known
