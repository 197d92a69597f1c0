"""Sleeping objects (sim/world.py): at rest and away from what moves, an object is locked out of
the contact solver; anything that moves near it wakes it, and it then behaves as before."""

import numpy as np
import pytest

from tamp_rearr.assets.builtin_objects import builtin_library
from tamp_rearr.config import WorldConfig
from tamp_rearr.sim.world import World
from tamp_rearr.types import PlanarPose


@pytest.fixture()
def world():
    lib = builtin_library()
    return World(WorldConfig(), [lib["sugar_box"], lib["tomato_soup_can"]])


def _lying_box(world):
    # The sugar box on its side, 4.5 cm tall, well away from the arm at its observation pose.
    from pydrake.math import RigidTransform, RollPitchYaw

    world.plant.SetFreeBodyPose(world.plant_context, world.objects["sugar_box"].body,
                                RigidTransform(RollPitchYaw(np.pi / 2, 0.0, 0.0), [0.45, 0.15, 0.05]))
    world._parked.discard("sugar_box")


def test_objects_at_rest_away_from_the_arm_sleep_and_keep_their_pose(world):
    world.set_pose("tomato_soup_can", PlanarPose(0.45, -0.15, 0.0, 0.0))
    _lying_box(world)
    world.advance(0.5)  # they land and settle
    settled = {n: world.pose(n).translation().copy() for n in ("sugar_box", "tomato_soup_can")}
    for _ in range(40):
        world.advance(0.005)  # as the primitives do while tracking a trajectory
    assert world.asleep == {"sugar_box", "tomato_soup_can"}
    for n, p in settled.items():
        assert np.linalg.norm(world.pose(n).translation() - p) < 1e-3


def test_an_object_dropped_onto_a_sleeping_one_wakes_it_and_lands_on_it(world):
    _lying_box(world)
    world.set_pose("tomato_soup_can", PlanarPose(0.45, -0.20, 0.0, 0.0))
    for _ in range(100):
        world.advance(0.005)
    assert "sugar_box" in world.asleep
    top = max(world.pose("sugar_box").translation()[2] + 0.02, 0.04)
    # The can, let go 8 cm above the box: it falls, wakes the box, and comes to rest on it.
    world.set_pose("tomato_soup_can", PlanarPose(0.45, 0.15, top + 0.08, 0.0))
    woke = False
    for _ in range(160):
        world.advance(0.005)
        woke |= "sugar_box" not in world.asleep
    assert woke
    assert world.pose("tomato_soup_can").translation()[2] > 0.03  # on the box, not through it
    assert world.max_speed(["tomato_soup_can"]) < 0.05


def test_sleeping_can_be_switched_off(world):
    world.sleeping_enabled = False
    world.set_pose("tomato_soup_can", PlanarPose(0.45, -0.15, 0.0, 0.0))
    for _ in range(100):
        world.advance(0.005)
    assert not world.asleep
