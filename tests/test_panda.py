"""The Panda in the world: actuators, self-collision filters, and IK with collisions on."""

import numpy as np
import pytest

from tamp_rearr.assets.builtin_objects import builtin_library
from tamp_rearr.assets.panda import ARM_JOINTS, FINGER_JOINTS, disabled_collision_pairs, panda_files
from tamp_rearr.config import WorldConfig
from tamp_rearr.motion.ik import solve_top_down_ik
from tamp_rearr.sim.world import World
from tamp_rearr.types import PlanarPose


@pytest.fixture(scope="module")
def world():
    lib = builtin_library()
    return World(WorldConfig(), [lib["sugar_box"], lib["tomato_soup_can"]])


def test_actuators_limits_and_filters(world):
    plant = world.plant
    assert plant.num_actuators() == len(ARM_JOINTS) + len(FINGER_JOINTS) == 9
    joint4 = plant.GetJointByName("panda_joint4", world.panda)
    assert joint4.position_upper_limits()[0] == pytest.approx(-0.0698)
    assert len(disabled_collision_pairs(panda_files().srdf)) >= 30
    # With the filters, the arm at rest is not in self-collision.
    query = plant.get_geometry_query_input_port().Eval(world.plant_context)
    inspector = query.inspector()
    robot = {int(i) for i in plant.GetBodyIndices(world.panda)}
    for pair in query.ComputePointPairPenetration():
        bodies = {int(plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()) for g in (pair.id_A, pair.id_B)}
        assert not bodies <= robot, "self-collision at the observation pose"


def test_finger_width_is_readable(world):
    q = world.plant.GetPositions(world.plant_context, world.panda)
    assert q[7] + q[8] == pytest.approx(0.08)


@pytest.mark.parametrize("x,y,z,yaw", [(0.30, -0.25, 0.10, 0.0), (0.30, 0.25, 0.10, 1.2),
                                       (0.68, -0.25, 0.05, -0.7), (0.68, 0.25, 0.05, 0.4)])
def test_ik_reaches_the_workspace_corners_with_collisions_on(world, x, y, z, yaw):
    result = solve_top_down_ik(world.plant, world.plant_context, world.scratch_plant_context, world.panda,
                               (x, y, z), yaw, min_distance=0.005)
    assert result.success, result.reason
    ctx = world.scratch_plant_context
    world.plant.SetPositions(ctx, world.panda, np.r_[result.q_arm, 0.04, 0.04])
    X = world.plant.GetFrameByName("panda_hand_tcp").CalcPoseInWorld(ctx)
    assert np.allclose(X.translation(), (x, y, z), atol=2e-3)
    assert X.rotation().matrix()[2, 2] == pytest.approx(-1.0, abs=1e-3)  # pointing down


def test_ik_refuses_to_put_the_hand_inside_an_object(world):
    world.set_pose("sugar_box", PlanarPose(0.45, 0.0, 0.0, 0.0))
    inside = solve_top_down_ik(world.plant, world.plant_context, world.scratch_plant_context, world.panda,
                               (0.45, 0.0, 0.03), 0.0, min_distance=0.005)
    assert not inside.success and "infeasible" in inside.reason
    free = solve_top_down_ik(world.plant, world.plant_context, world.scratch_plant_context, world.panda,
                             (0.45, 0.0, 0.03), 0.0, min_distance=None)
    assert free.success  # the same pose is kinematically fine: the collision check is what refused it


def test_unreachable_target_is_a_result_not_an_exception(world):
    result = solve_top_down_ik(world.plant, world.plant_context, world.scratch_plant_context, world.panda,
                               (1.4, 0.0, 0.1), 0.0)
    assert not result.success and result.q_arm is None
