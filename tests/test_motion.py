"""Primitives on the simulated Panda, and planning that accounts for the carried object."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from tamp_rearr.assets.builtin_objects import builtin_library
from tamp_rearr.assets.panda import Q_READY
from tamp_rearr.config import MotionConfig, WorldConfig
from tamp_rearr.motion.ik import solve_top_down_ik
from tamp_rearr.motion.planner import path_clearance, plan_transfer, timed_line
from tamp_rearr.motion.planning_scene import build_planning_scene
from tamp_rearr.motion.primitives import PandaPrimitives
from tamp_rearr.policy.agent import GOAL_PLACE_SLACK, SET_ASIDE_SLACK
from tamp_rearr.policy.oracle import _tcp_from_in_hand, grasp_candidates
from tamp_rearr.sim.footprint import long_axis
from tamp_rearr.sim.metrics import in_bin, yaw_error
from tamp_rearr.sim.world import World
from tamp_rearr.types import PlanarPose

WORLD = WorldConfig()


@pytest.fixture(scope="module")
def cell():
    lib = builtin_library()
    models = {n: lib[n] for n in ("foam_brick", "sugar_box", "mustard_bottle", "tomato_soup_can",
                                     "phillips_screwdriver")}
    world = World(WORLD, list(models.values()))
    return world, models, PandaPrimitives(world, models, WORLD, MotionConfig())


def reset(world, robot, poses: dict):
    world.reset()
    robot.held = None
    for name, pose in poses.items():
        world.set_pose(name, pose)
    world.advance(0.3)


def grasp_object(robot, models, world, name):
    cand = grasp_candidates(models[name], world.planar_pose(name))[0]
    return robot.grasp(cand.x, cand.y, cand.z, cand.theta)


def test_grasp_lifts_the_box_and_discard_drops_it_in_the_bin(cell):
    world, models, robot = cell
    reset(world, robot, {"foam_brick": PlanarPose(0.5, 0.1, 0.0, 0.4)})
    out = grasp_object(robot, models, world, "foam_brick")
    assert out.executed and out.held == "foam_brick", out.reason
    assert world.pose("foam_brick").translation()[2] > 0.08  # lifted well above the table
    assert out.finger_width > MotionConfig().grasp_width_threshold
    out = robot.discard()
    assert out.executed, out.reason
    world.advance(0.5)
    assert in_bin(world.centre_pose("foam_brick"), WORLD)
    assert robot.held is None


def test_a_long_object_is_let_go_lengthwise_over_the_bin(cell):
    # A 20 cm screwdriver is almost as wide as the bin (24 cm): carried across it and dropped
    # from 30 cm, one bounced onto the rim in a benchmark episode and stayed there. It is
    # now turned to lie along the bin's long side (30 cm) before it is let go.
    world, models, robot = cell
    reset(world, robot, {"phillips_screwdriver": PlanarPose(0.488, -0.055, 0.0, -2.297)})
    assert robot.grasp(0.508, -0.033, 0.012, 0.844).held == "phillips_screwdriver"
    at_release = {}
    release = robot._release

    def spy(out, extra=0.0):
        axis = world.planar_pose("phillips_screwdriver").yaw + long_axis(models["phillips_screwdriver"].footprint)
        at_release.update(axis=axis)
        release(out, extra)

    robot._release = spy
    try:
        out = robot.discard()
    finally:
        del robot._release
    assert out.executed, out.reason
    assert abs(np.sin(at_release["axis"])) < np.sin(np.radians(10))  # along the bin's x side
    world.advance(0.5)
    assert in_bin(world.centre_pose("phillips_screwdriver"), WORLD), world.centre_pose("phillips_screwdriver")


def test_a_screwdriver_lying_on_its_side_against_the_bins_wall_is_in_the_bin(cell):
    # 16-20 selective episode 6 at db84833: a phillips screwdriver dropped into the bin came to
    # rest on its side against the long wall. Its frame's origin, on the handle's underside, lay
    # 1 mm past the wall, and the episode was scored as a non-target left out of the bin.
    world, models, robot = cell
    reset(world, robot, {})
    name = "phillips_screwdriver"
    (bx, by), (_, ly, _) = WORLD.bin_center, WORLD.bin_size
    world.set_pose(name, PlanarPose(bx, by, 0.05, 0.0))
    # Rolled a quarter turn about its long (x) axis, its underside towards the wall at y = by - ly/2.
    rolled = RigidTransform(RollPitchYaw(-np.pi / 2, 0.0, 0.0), [bx, by - ly / 2 + 0.0005, 0.027])
    world.plant.SetFreeBodyPose(world.plant_context, world.objects[name].body, rolled)
    world.advance(0.5)
    origin, centre = world.planar_pose(name), world.centre_pose(name)
    assert world.tilt(name) > np.radians(60) and centre.z < 0.05, (world.tilt(name), centre)  # lying in the bin
    assert abs(origin.y - (by - ly / 2)) < 0.004, origin  # its origin at the wall
    assert in_bin(centre, WORLD) and centre.y > by - ly / 2 + 0.01, centre


def discard_one_after_another(robot, models, world, names, at_release):
    """Grasp and discard each object in turn into an empty bin; asserts that every one ends in
    the bin and returns `at_release()` as it was at each let-go."""
    robot.discards = 0
    seen = []
    release = robot._release

    def spy(out, extra=0.0):
        seen.append(at_release())
        release(out, extra)

    robot._release = spy
    try:
        for name in names:
            assert grasp_object(robot, models, world, name).held == name
            assert robot.discard().executed
    finally:
        del robot._release
    world.advance(0.5)
    poses = [world.centre_pose(n) for n in names]
    assert all(in_bin(p, WORLD) for p in poses), poses
    return seen


def test_objects_dropped_one_after_another_go_to_different_quarters_of_the_bin(cell):
    # Dropped on one spot, objects pile up and the top of the pile stands above the rim (not
    # in the bin by the metric's definition): in a benchmark episode a cup did.
    world, models, robot = cell
    names = ("foam_brick", "tomato_soup_can", "sugar_box")
    reset(world, robot, {n: PlanarPose(0.42 + 0.1 * i, -0.1 + 0.12 * i, 0.0, 0.3) for i, n in enumerate(names)})
    spots = discard_one_after_another(robot, models, world, names,
                                      lambda: world.tcp_pose().translation()[:2].copy())
    assert min(np.linalg.norm(a - b) for i, a in enumerate(spots) for b in spots[i + 1:]) > 0.05, spots


def test_a_discarded_object_is_let_go_low_in_the_bin_not_dropped_from_the_carrying_height(cell):
    # Let go 30 cm up, an orange bounced out of the bin, a mustard bottle toppled over its wall
    # and a soup can bounced off the pile inside: each was lost to its episode. The hand now
    # goes down into the bin and lets go a few centimetres above the floor, or above the rim
    # where the pile below is high, over the quarter with the lowest pile.
    world, models, robot = cell
    names = ("mustard_bottle", "tomato_soup_can")
    reset(world, robot, {n: PlanarPose(0.45, -0.1 + 0.2 * i, 0.0, 0.3) for i, n in enumerate(names)})
    lowest = discard_one_after_another(robot, models, world, names, lambda: robot._lowest_point(robot.held))
    floor, rim = 0.01, WORLD.bin_size[2]
    assert lowest[0] < floor + 0.05, lowest  # the bottle's base 4 cm above the empty bin's floor
    assert lowest[1] < rim, lowest  # beside the lying bottle, inside the walls
    assert all(world.tilt(n) < 2.0 for n in names)


def test_a_push_that_would_start_on_top_of_an_object_is_refused_before_the_arm_moves(cell):
    # Closed fingers driven down onto a flat box by the arm's gains pressed it through the table
    # (it "fell off the table" in a benchmark episode). Such a push fails to plan.
    world, models, robot = cell
    reset(world, robot, {"foam_brick": PlanarPose(0.50, 0.10, 0.0, 0.0)})
    before = world.planar_pose("foam_brick")
    out = robot.push(0.50, 0.10, 0.0)
    assert not out.executed and "start on top of an object" in out.reason, out.reason
    after = world.planar_pose("foam_brick")
    assert np.hypot(after.x - before.x, after.y - before.y) < 0.002
    out = robot.push(0.50 - 0.0375 - 0.03, 0.10, 0.0)  # 3 cm behind its edge: pushed as usual
    assert out.executed, out.reason
    assert world.planar_pose("foam_brick").x > before.x + 0.03


def test_a_grasp_near_the_robot_base_comes_straight_down_on_one_ik_branch():
    # Near the base the descent's IK waypoints flipped the elbow between two of them (each a
    # fine top-down pose); the joint-space move between them swung the TCP 2.8 cm off its line,
    # a finger landed on the cup and knocked it out of the workspace (a benchmark episode, twice).
    # The jaw turned by pi has a straight descent: that one is taken.
    lib = builtin_library()
    models = {"cup_a": lib["cup_a"]}
    world = World(WORLD, list(models.values()))
    robot = PandaPrimitives(world, models, WORLD, MotionConfig())
    reset(world, robot, {"cup_a": PlanarPose(0.285, -0.076, 0.0, -0.84)})
    out = robot.grasp(0.285, -0.076, 0.03, -2.9)
    assert out.held == "cup_a", out.reason
    # The executed descent (after the transfer to the pre-grasp pose) keeps the TCP on its line.
    descent = out.trajectories[1]
    scene = robot._scene()
    for t in np.linspace(descent.start_time(), descent.end_time(), 40):
        p = scene.tcp_pose(np.r_[descent.value(t)[:, 0], 0.04, 0.04]).translation()
        assert np.hypot(p[0] - 0.285, p[1] + 0.076) < 0.005, (t, p)


def test_the_held_object_is_the_one_the_jaw_pinches_not_the_nearest_one():
    # A jaw pinching a mug's rim has the mug's centre 3.7 cm away; a screwdriver lying beside
    # the rim, on a face that puts its origin 2 cm up, is nearer. Taken for the held object, it
    # made every placement plan for a screwdriver hanging 17 cm below the hand while the real
    # mug stood against the fingers, and all of them failed (a benchmark episode).
    from pydrake.math import RigidTransform, RollPitchYaw

    lib = builtin_library()
    models = {n: lib[n] for n in ("mug", "phillips_screwdriver")}
    world = World(WORLD, list(models.values()))
    robot = PandaPrimitives(world, models, WORLD, MotionConfig())
    reset(world, robot, {"mug": PlanarPose(0.5, 0.0, 0.0, 0.0)})
    world._parked.discard("phillips_screwdriver")
    world.plant.SetFreeBodyPose(world.plant_context, world.objects["phillips_screwdriver"].body,
                                RigidTransform(RollPitchYaw(-2 * np.pi / 3, 0.0, np.pi / 2), [0.438, 0.0, 0.0201]))
    world.advance(0.5)
    rim = np.array([0.5 - 0.037, 0.0])  # the middle of the mug's wall, on the screwdriver's side
    screwdriver = world.pose("phillips_screwdriver").translation()
    assert np.hypot(*(screwdriver[:2] - rim)) < 0.037 and screwdriver[2] > 0.02
    out = robot.grasp(*rim, 0.082 - 0.012, np.pi / 2)
    assert out.held == "mug" and robot.held == "mug", out.reason
    assert world.pose("mug").translation()[2] > 0.08
    assert world.finger_gap("mug") < 0.002 < world.finger_gap("phillips_screwdriver")


def test_a_toppled_object_is_known_by_its_whole_outline_when_grasped(cell):
    # A mustard bottle lying on its side reaches 15 cm from its base, far outside its upright
    # footprint: a grasp at its cap must leave the bottle itself out of the hand's clearance
    # check, not count it as a neighbour in the way.
    from pydrake.math import RigidTransform, RollPitchYaw

    world, models, robot = cell
    reset(world, robot, {})
    world._parked.discard("mustard_bottle")
    world.plant.SetFreeBodyPose(world.plant_context, world.objects["mustard_bottle"].body,
                                RigidTransform(RollPitchYaw(np.pi / 2, 0.0, 0.4), [0.45, 0.0, 0.027]))
    world.advance(0.3)
    assert world.tilt("mustard_bottle") > np.radians(80)
    cap = np.array([0.45, 0.0]) + 0.16 * np.array([np.sin(0.4), -np.cos(0.4)])  # its axis, turned
    assert robot._object_at(*cap) == "mustard_bottle"
    assert robot._object_at(0.45 - 0.2, 0.0) is None


def test_placed_object_lands_within_1cm_and_5deg(cell):
    world, models, robot = cell
    reset(world, robot, {"sugar_box": PlanarPose(0.40, -0.15, 0.0, 0.3)})
    assert grasp_object(robot, models, world, "sugar_box").held == "sugar_box"
    goal = PlanarPose(0.55, 0.15, 0.0, 1.4)
    X_TO = world.tcp_pose().inverse() @ world.pose("sugar_box")
    x, y, yaw = _tcp_from_in_hand(goal, X_TO)
    out = robot.place(x, y, yaw)
    assert out.executed, out.reason
    world.advance(0.3)
    final = world.planar_pose("sugar_box")
    assert np.hypot(final.x - goal.x, final.y - goal.y) < 0.01
    assert yaw_error(final.yaw, goal.yaw, 1) < np.radians(5)


def test_a_place_beside_a_standing_neighbour_fails_to_plan_instead_of_dropping_the_object_from_above_it(cell):
    # The hand (20 cm wide) cannot come down to the table next to a standing sugar box. Lifting
    # the release point over the box would let the held object fall 17 cm; the place is
    # refused, nothing moves, and the object stays in the hand for the agent's next choice.
    world, models, robot = cell
    reset(world, robot, {"foam_brick": PlanarPose(0.40, -0.15, 0.0, 0.0),
                         "sugar_box": PlanarPose(0.50, 0.19, 0.0, 0.0)})
    assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
    X_TO = world.tcp_pose().inverse() @ world.pose("foam_brick")
    x, y, yaw = _tcp_from_in_hand(PlanarPose(0.50, 0.10, 0.0, 0.0), X_TO)
    out = robot.place(x, y, yaw)
    assert not out.executed and "neighbour is in the way" in out.reason, out.reason
    assert robot.held == "foam_brick" and world.planar_pose("foam_brick").z > 0.05
    assert world.tilt("sugar_box") < 0.05


def test_a_carry_is_planned_with_the_fingers_where_they_stand_around_the_held_object(cell, monkeypatch):
    # Table 3, 10 objects, unsequenced, episode 0 at 835c076: a carry planned with the fingers
    # closed (as commanded) swept a finger, really 2.7 cm out on the lemon's side, into a
    # standing mustard bottle, which fell onto a goal spot. Every transfer with something in
    # the jaw (to the place, back to the observation pose, to the bin) plans with the fingers
    # at the held object's width; an empty hand plans with the fingers as commanded.
    from tamp_rearr.motion import primitives

    world, models, robot = cell
    planned = []
    real_plan = primitives.plan_transfer

    def recording(scene, q0, q1, fingers, *args, **kwargs):
        planned.append((robot.held, float(fingers), world.finger_width() / 2))
        return real_plan(scene, q0, q1, fingers, *args, **kwargs)

    monkeypatch.setattr(primitives, "plan_transfer", recording)
    reset(world, robot, {"foam_brick": PlanarPose(0.45, -0.10, 0.0, 0.0)})
    assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
    X_TO = world.tcp_pose().inverse() @ world.pose("foam_brick")
    x, y, yaw = _tcp_from_in_hand(PlanarPose(0.50, 0.12, 0.0, 0.0), X_TO)
    held_from = len(planned)
    out = robot.place(x, y, yaw)
    assert out.executed, out.reason
    brick = world.planar_pose("foam_brick")
    assert np.hypot(brick.x - 0.50, brick.y - 0.12) < 0.01
    assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
    assert robot.discard().executed and in_bin(world.centre_pose("foam_brick"), WORLD)
    carrying = [p for p in planned if p[0] == "foam_brick"]
    assert len(carrying) >= 2 and len(planned) > len(carrying)  # carries, and empty-handed moves
    for _, fingers, standing in carrying:
        assert standing > 0.02 and fingers == pytest.approx(standing, abs=1e-6)  # the brick is 5 cm wide
    assert all(fingers > 0.035 for held, fingers, _ in planned[held_from:] if held is None)  # opened


@pytest.mark.parametrize("beyond_face, slacks", [
    (0.0015, ((0.0, False), (GOAL_PLACE_SLACK, True), (SET_ASIDE_SLACK, True))),
    (-0.0075, ((GOAL_PLACE_SLACK, False), (SET_ASIDE_SLACK, True))),
], ids=["short_of_the_clearance", "into_the_held_object"])
def test_a_placement_given_slack_moves_aside_to_clear_a_neighbour_the_exact_spot_would_touch(cell, beyond_face, slacks):
    # Table 3, 20 objects, accessibility graph, episode 9 at 1baf4ae: a bowl that slid in the
    # jaw as it was lifted came 4.7 mm into a pudding box when put back where it was picked up,
    # so putting it back was refused, and it went to the bin. Set aside or put back, a
    # placement may move sideways until the held object keeps its clearance (1.5 cm at most);
    # at its goal, 1 cm at most (a plum 0.7 cm off its own goal beside a cup's: Table 3, 10
    # objects, unsequenced, episode 5 at 835c076).
    world, models, robot = cell
    can = PlanarPose(0.5375 + 0.033 + beyond_face, 0.10, 0.0, 0.0)  # the can's side this far beyond the brick's
    for slack, placed in slacks:
        reset(world, robot, {"foam_brick": PlanarPose(0.40, -0.15, 0.0, 0.0), "tomato_soup_can": can})
        assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
        X_TO = world.tcp_pose().inverse() @ world.pose("foam_brick")
        x, y, yaw = _tcp_from_in_hand(PlanarPose(0.50, 0.10, 0.0, 0.0), X_TO)
        out = robot.place(x, y, yaw, slack=slack)
        assert out.executed == placed, (slack, out.reason)
        world.advance(0.3)
        after = world.planar_pose("tomato_soup_can")
        assert np.hypot(after.x - can.x, after.y - can.y) < 0.003 and world.tilt("tomato_soup_can") < 0.05
        if placed:
            brick = world.planar_pose("foam_brick")
            assert "aside, clear of a neighbour" in out.reason
            assert max(0.0015, -beyond_face) < 0.50 - brick.x < slack + 0.003 and abs(brick.y - 0.10) < 0.005
        else:
            assert "neighbour is in the way" in out.reason and robot.held == "foam_brick"


def test_a_placement_that_may_touch_a_neighbour_comes_down_against_it_and_others_do_not(cell):
    # Table 3, 20 objects, position graph, episode 12 at 1baf4ae: a bowl, a target, put back
    # where it had stood wedged between two boxes, came 0.1-0.4 mm into one or the other
    # wherever the release point moved; every placement was refused and it went to the bin.
    # The last try before the bin now puts an object back letting it touch its neighbours,
    # within PLACE_TOUCH_ALLOWANCE; deeper, it is refused as before.
    world, models, robot = cell
    # (m into the brick's face as placed; the planning scene measures 0.7-0.8 mm less.)
    for into, touching, placed in ((0.0005, False, False), (0.0005, True, True), (0.0025, True, False)):
        can = PlanarPose(0.5375 + 0.033 - into, 0.10, 0.0, 0.0)
        reset(world, robot, {"foam_brick": PlanarPose(0.40, -0.15, 0.0, 0.0), "tomato_soup_can": can})
        assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
        X_TO = world.tcp_pose().inverse() @ world.pose("foam_brick")
        x, y, yaw = _tcp_from_in_hand(PlanarPose(0.50, 0.10, 0.0, 0.0), X_TO)
        out = robot.place(x, y, yaw, touching=touching)
        assert out.executed == placed, (into, touching, out.reason)
        world.advance(0.3)
        after = world.planar_pose("tomato_soup_can")
        assert np.hypot(after.x - can.x, after.y - can.y) < 0.002 and world.tilt("tomato_soup_can") < 0.05
        if placed:
            brick = world.planar_pose("foam_brick")
            assert np.hypot(brick.x - 0.50, brick.y - 0.10) < 0.005 and world.tilt("foam_brick") < 0.05
            assert robot.held is None
        else:
            assert "neighbour is in the way" in out.reason and robot.held == "foam_brick"


@pytest.mark.parametrize("under, placed", [(0.01, False), (-0.03, True)], ids=["under its edge", "3 cm off"])
def test_a_held_object_is_not_let_down_onto_a_low_neighbour_under_its_edge(under, placed):
    # Table 3, 20 objects, graph none, episode 12 at 1baf4ae: a rim-held bowl placed at its goal
    # 1.1 cm into a lemon beside it rose 2 cm to clear it, came down with its rim on the lemon,
    # and the lemon could not be grasped from under it. A marker lying 1 cm under a foam brick's
    # edge (1.9 cm tall: the release point would clear it 2 cm up) refuses the placement; 3 cm
    # off the edge, it does not.
    lib = builtin_library()
    models = {n: lib[n] for n in ("foam_brick", "large_marker")}
    world = World(WORLD, list(models.values()))
    robot = PandaPrimitives(world, models, WORLD, MotionConfig())
    marker = PlanarPose(0.50 + 0.0375 - under, 0.10, 0.0, np.pi / 2)  # its axis along y, `under` inside the face
    reset(world, robot, {"foam_brick": PlanarPose(0.40, -0.15, 0.0, 0.0), "large_marker": marker})
    assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
    X_TO = world.tcp_pose().inverse() @ world.pose("foam_brick")
    x, y, yaw = _tcp_from_in_hand(PlanarPose(0.50, 0.10, 0.0, 0.0), X_TO)
    before = world.planar_pose("large_marker")
    out = robot.place(x, y, yaw)
    assert out.executed == placed, out.reason
    world.advance(0.3)
    after = world.planar_pose("large_marker")
    assert np.hypot(after.x - before.x, after.y - before.y) < 0.003
    if placed:
        brick = world.planar_pose("foam_brick")
        assert np.hypot(brick.x - 0.50, brick.y - 0.10) < 0.005 and world.tilt("foam_brick") < 0.05
    else:
        assert "would come down on it" in out.reason and robot.held == "foam_brick"


@pytest.mark.parametrize("gap, placed", [(0.07, True), (0.06, False)], ids=["7 cm off", "6 cm off"])
def test_a_placement_beside_a_standing_cup_leaves_the_cup_where_it_stood(gap, placed):
    # Opened all the way to let go, the jaw shoved a cup standing 7 cm from the TCP along it
    # 2 cm aside, and a cup standing beside a goal toppled (a benchmark episode). The jaw now
    # opens only as far as the neighbours leave room, and a placement whose fingers, as wide
    # as the held brick, would touch the cup is refused before anything moves.
    lib = builtin_library()
    models = {n: lib[n] for n in ("foam_brick", "cup_a")}
    world = World(WORLD, list(models.values()))
    robot = PandaPrimitives(world, models, WORLD, MotionConfig())
    reset(world, robot, {"foam_brick": PlanarPose(0.40, -0.15, 0.0, 0.0), "cup_a": PlanarPose(0.50, 0.10 + gap, 0.0, 0.0)})
    assert grasp_object(robot, models, world, "foam_brick").held == "foam_brick"
    X_TO = world.tcp_pose().inverse() @ world.pose("foam_brick")
    x, y, yaw = _tcp_from_in_hand(PlanarPose(0.50, 0.10, 0.0, 0.0), X_TO)
    assert abs(np.cos(yaw)) > 0.99  # the jaw closes along y, towards the cup
    cup = world.planar_pose("cup_a")
    out = robot.place(x, y, yaw)
    assert out.executed == placed, out.reason
    world.advance(0.3)
    after = world.planar_pose("cup_a")
    assert np.hypot(after.x - cup.x, after.y - cup.y) < 0.005 and world.tilt("cup_a") < 0.05
    if placed:
        brick = world.planar_pose("foam_brick")
        assert np.hypot(brick.x - 0.50, brick.y - 0.10) < 0.01 and robot.held is None
    else:
        assert "neighbour is in the way" in out.reason and robot.held == "foam_brick"


def test_an_empty_hand_with_no_way_back_open_goes_back_closed_before_anything_else(cell, monkeypatch):
    # Table 3, 10 objects, unsequenced, episode 0 (rebuilt at e96082d): after a lemon was
    # placed near the robot's base, no way back for the open fingers could be planned, and the
    # arm took the optimiser's path 2.2 mm from a standing mustard bottle; a finger touched it.
    # Closed, the jaw is 8 cm narrower: the way back is planned so, from where the arm is,
    # before any lift or close call.
    from tamp_rearr.assets.panda import Q_OBSERVE
    from tamp_rearr.motion import primitives
    from tamp_rearr.motion.planner import Plan, plan_transfer
    from tamp_rearr.motion.primitives import MotionOutcome

    world, models, robot = cell
    reset(world, robot, {"mustard_bottle": PlanarPose(0.3588, 0.0036, 0.0, 1.4443)})
    world.hold_arm(np.array([-1.7414, 1.4957, 1.9965, -2.6114, -1.175, 1.4393, -2.8973]), 0.04)
    world.advance(0.3)
    start = world.arm_positions()
    asked = []

    def only_closed(scene, q0, q1, fingers, *args, **kwargs):
        asked.append((float(fingers), float(np.abs(q0 - start).max())))
        if fingers > 0.01:  # as in the episode: the open fingers have no way back
            return Plan(False, None, "refused by the test", 0.0, "none", {})
        return plan_transfer(scene, q0, q1, fingers, *args, **kwargs)

    monkeypatch.setattr(primitives, "plan_transfer", only_closed)
    robot.go_observe(MotionOutcome("PLACE", True, "", world.finger_width()))
    world.advance(0.5)
    assert asked[0][0] == pytest.approx(0.04) and asked[1][0] == 0.0 and asked[1][1] < 0.01, asked
    assert world.finger_width() < 0.004
    assert np.abs(world.arm_positions() - Q_OBSERVE).max() < 0.05
    assert world.tilt("mustard_bottle") < 0.05
    # The open fingers about an object (a tall one let go low, seen from 12 cm up): the jaw
    # does not close on it; the way back is planned open.
    reset(world, robot, {"foam_brick": PlanarPose(0.50, 0.05, 0.0, 0.0)})
    cand = grasp_candidates(models["foam_brick"], world.planar_pose("foam_brick"))[0]
    scene = build_planning_scene(WORLD, [(models["foam_brick"], world.pose("foam_brick"))])
    around = solve_top_down_ik(scene.plant, scene.plant_context, scene.plant_context, scene.panda,
                               (cand.x, cand.y, 0.035), cand.theta - np.pi, q_seed=Q_READY, min_distance=0.001)
    assert around.success, around.reason
    world.hold_arm(around.q_arm, 0.04)
    world.advance(0.3)
    start, asked[:] = world.arm_positions(), []
    jaw = []
    move_fingers = robot._fingers
    monkeypatch.setattr(robot, "_fingers", lambda finger, *args: (jaw.append(finger), move_fingers(finger, *args)))
    robot.go_observe(MotionOutcome("PLACE", True, "", world.finger_width()))
    assert asked and all(fingers == pytest.approx(0.04) for fingers, _ in asked), asked
    assert 0.0 not in jaw, jaw  # never closed on the brick


def test_the_way_back_to_the_observation_pose_is_planned_from_higher_up_not_taken_blind(cell, monkeypatch):
    # After placing a mustard bottle, no path back to the observation pose could be planned
    # from beside it, nor from the safe height, and the joint-space line taken instead swept
    # the bottle over (a benchmark episode; the arm pose is that episode's). Planned again from
    # higher up, the way back leaves the bottle standing.
    from tamp_rearr.assets.panda import Q_OBSERVE
    from tamp_rearr.motion import primitives
    from tamp_rearr.motion.planner import Plan, plan_transfer
    from tamp_rearr.motion.primitives import MotionOutcome

    world, models, robot = cell
    reset(world, robot, {"mustard_bottle": PlanarPose(0.3588, 0.0036, 0.0, 1.4443)})
    world.hold_arm(np.array([-1.7414, 1.4957, 1.9965, -2.6114, -1.175, 1.4393, -2.8973]), 0.0328)
    world.advance(0.3)
    assert world.tcp_pose().translation()[2] == pytest.approx(0.269, abs=0.005)
    starts = []

    def only_from_high_up(scene, q0, q1, fingers, *args, **kwargs):
        height = scene.tcp_pose(np.r_[q0, fingers, fingers]).translation()[2]
        starts.append(height)
        if height < 0.39:  # as in the episode: nothing with the full margin, no close call
            return Plan(False, None, "refused by the test", 0.0, "none", {})
        return plan_transfer(scene, q0, q1, fingers, *args, **kwargs)

    monkeypatch.setattr(primitives, "plan_transfer", only_from_high_up)
    robot.go_observe(MotionOutcome("PLACE", True, "", world.finger_width()))
    world.advance(0.5)
    assert world.tilt("mustard_bottle") < 0.05
    assert np.abs(world.arm_positions() - Q_OBSERVE).max() < 0.05
    assert max(starts) > 0.39


def test_planning_can_assume_an_object_elsewhere_or_gone_without_moving_anything(cell):
    # The oracle's look-ahead asks whether a grasp would still be reachable with another object
    # standing at its goal: a standing sugar box beside the brick, along the 20 cm hand, is in
    # the way at both jaw yaws; assumed gone, the grasp is reachable again.
    world, models, robot = cell
    reset(world, robot, {"foam_brick": PlanarPose(0.50, 0.10, 0.0, 0.0), "sugar_box": PlanarPose(0.50, -0.30, 0.0, 0.0)})
    cand = grasp_candidates(models["foam_brick"], world.planar_pose("foam_brick"))[0]
    grasp = (cand.x, cand.y, cand.z, cand.theta)
    assert robot.choose_grasp_yaw(*grasp)[0] is not None
    jaw = np.array([-np.sin(cand.theta), np.cos(cand.theta)])  # the direction the jaw closes in
    beside = RigidTransform([cand.x + 0.08 * jaw[0], cand.y + 0.08 * jaw[1], 0.0])
    with robot.assuming({"sugar_box": beside}):
        yaw, why = robot.choose_grasp_yaw(*grasp)
        assert yaw is None and why.count("grasp pose against a neighbour") == 2, why  # the log says which
    assert robot.choose_grasp_yaw(*grasp)[0] is not None  # the assumption ends with the block
    assert world.planar_pose("sugar_box").y == pytest.approx(-0.30, abs=1e-3)  # and nothing moved
    world.set_pose("sugar_box", PlanarPose(float(beside.translation()[0]), float(beside.translation()[1]), 0.0, 0.0))
    world.advance(0.2)
    assert robot.choose_grasp_yaw(*grasp)[0] is None
    with robot.assuming({"sugar_box": None}):
        assert robot.choose_grasp_yaw(*grasp)[0] is not None


def test_a_grasp_refused_for_a_neighbour_in_the_hands_way_says_where_that_neighbour_is(cell):
    # The policy asks the neighbour named here to make room, not merely the nearest one: a low
    # screwdriver nearer to the brick than the standing sugar box that blocks the hand.
    world, models, robot = cell
    reset(world, robot, {"foam_brick": PlanarPose(0.50, 0.10, 0.0, 0.0)})
    cand = grasp_candidates(models["foam_brick"], world.planar_pose("foam_brick"))[0]
    jaw = np.array([-np.sin(cand.theta), np.cos(cand.theta)])  # the direction the jaw closes in
    across = np.array([jaw[1], -jaw[0]])
    box_xy = np.array([cand.x, cand.y]) + 0.08 * jaw
    screwdriver_xy = np.array([cand.x, cand.y]) + 0.06 * across
    reset(world, robot, {"foam_brick": PlanarPose(0.50, 0.10, 0.0, 0.0),
                         "sugar_box": PlanarPose(*box_xy, 0.0, 0.0),
                         "phillips_screwdriver": PlanarPose(*screwdriver_xy, 0.0, float(cand.theta) + np.pi / 2)})
    out = robot.grasp(cand.x, cand.y, cand.z, cand.theta)
    assert not out.executed and "no reachable grasp" in out.reason, out.reason
    assert out.in_the_way, out.reason
    nearest = np.array(out.in_the_way[0])
    box = world.planar_pose("sugar_box")
    assert np.hypot(nearest[0] - box.x, nearest[1] - box.y) < 0.02, out.in_the_way
    assert all(np.linalg.norm(np.array(p) - screwdriver_xy) > 0.03 for p in out.in_the_way), out.in_the_way
    brick = world.planar_pose("foam_brick")
    assert (brick.x, brick.y) == pytest.approx((0.50, 0.10), abs=2e-3)  # nothing moved

def test_push_moves_the_object_it_hits(cell):
    world, models, robot = cell
    reset(world, robot, {"tomato_soup_can": PlanarPose(0.50, 0.0, 0.0, 0.0)})
    out = robot.push(0.40, 0.0, 0.0)  # from 10 cm behind, towards +x
    assert out.executed, out.reason
    world.advance(0.3)
    assert world.planar_pose("tomato_soup_can").x > 0.52


@pytest.mark.parametrize("neighbour, pose", [
    # The hand's body, 20 cm wide across the push and 8 cm up at push height, passes over a
    # low object's neighbours but not a standing sugar box (17.5 cm) beside the stroke.
    ("sugar_box", PlanarPose(0.52, 0.085, 0.0, 0.0)),
    # A standing mustard bottle (17.5 cm) just ahead of the push's start and beside it, its
    # outline 1.2 cm from the stroke's line: the fingers would at most brush it, but the hand's
    # body sweeps it over. (16-20 selective episode 3: such a bottle, counted as pushed, fell.)
    ("mustard_bottle", PlanarPose(0.438, 0.012 + 0.0425, 0.0, np.pi / 2)),
], ids=["beside the stroke", "grazed by the stroke"])
def test_a_push_is_refused_where_the_hand_would_sweep_a_tall_neighbour_over(cell, neighbour, pose):
    world, models, robot = cell
    reset(world, robot, {"tomato_soup_can": PlanarPose(0.50, 0.0, 0.0, 0.0), neighbour: pose})
    before = world.planar_pose(neighbour)
    out = robot.push(0.40, 0.0, 0.0)
    assert not out.executed and "the hand (not the fingers) would hit" in out.reason, out.reason
    world.advance(0.2)
    after = world.planar_pose(neighbour)
    assert np.hypot(after.x - before.x, after.y - before.y) < 0.002 and world.tilt(neighbour) < 0.05


def test_unreachable_targets_are_failed_outcomes_not_exceptions(cell):
    world, models, robot = cell
    reset(world, robot, {})
    out = robot.grasp(1.3, 0.0, 0.05, 0.0)
    assert not out.executed and "no reachable grasp" in out.reason
    assert robot.push(1.3, 0.4, 0.0).executed is False
    assert robot.place(0.5, 0.0, 0.0).reason == "nothing held"
    # Fingertips 8 mm above an empty table: no neighbour to blame, and the reason says so.
    assert "grasp pose beyond the joint limits or against the table" in robot.choose_grasp_yaw(0.40, 0.0, 0.008, 0.0)[1]


def test_grasp_yaw_takes_the_half_turn_that_is_reachable(cell):
    world, models, robot = cell
    reset(world, robot, {})
    scene = build_planning_scene(WORLD, [])
    theta = -2.75  # at this spot the wrist cannot reach theta, but theta + pi is fine
    r = solve_top_down_ik(scene.plant, scene.plant_context, scene.plant_context, scene.panda,
                          (0.65, 0.25, 0.05), theta, q_seed=Q_READY)
    assert not r.success
    yaw, why = robot.choose_grasp_yaw(0.65, 0.25, 0.05, theta)
    assert yaw == pytest.approx(theta + np.pi), why


def test_transfer_keeps_the_carried_object_clear_of_a_tall_obstacle():
    lib = builtin_library()
    bottle, box = lib["mustard_bottle"], lib["foam_brick"]
    from pydrake.math import RigidTransform

    obstacle = [(bottle, RigidTransform([0.48, 0.0, 0.0]))]
    # A box hanging 12 cm below the hand's TCP (the TCP is 0.1034 m below panda_hand).
    X_HO = RigidTransform([0.0, 0.0, 0.1034 + 0.12])
    with_held = build_planning_scene(WORLD, obstacle, held=(box, X_HO))
    without = build_planning_scene(WORLD, obstacle)

    def ik(scene, y):
        r = solve_top_down_ik(scene.plant, scene.plant_context, scene.plant_context, scene.panda,
                              (0.48, y, 0.33), 0.0, q_seed=Q_READY, min_distance=0.005, finger=0.0)
        assert r.success, r.reason
        return r.q_arm

    q0, q1 = ik(with_held, -0.22), ik(with_held, 0.22)
    fingers = np.zeros(2)
    # The straight joint-space move clears the bottle with the empty hand but not with the box.
    line = timed_line(q0, q1)
    assert path_clearance(without, line, fingers) > 0.0
    assert path_clearance(with_held, line, fingers) < 0.0
    plan = plan_transfer(with_held, q0, q1, 0.0, min_distance=0.01)
    assert plan.success, plan.reason
    assert path_clearance(with_held, plan.trajectory, fingers, samples=100) > 0.0


def test_planning_an_impossible_transfer_returns_a_failed_plan():
    scene = build_planning_scene(WORLD, [])
    q0 = np.array(Q_READY)
    q_bad = q0.copy()
    q_bad[1] = 1.7  # shoulder folded forward: the arm would be inside the table
    plan = plan_transfer(scene, q0, q_bad, 0.04)
    assert not plan.success and plan.trajectory is None and plan.reason


def test_push_turns_the_closed_jaw_by_a_half_turn_when_the_wrist_needs_it(cell):
    world, models, robot = cell
    theta = -2.75  # the wrist cannot take this yaw here (see the grasp test); the closed jaw
    start = np.array([0.65, 0.25])  # pushes just as well turned by pi
    d = np.array([np.cos(theta), np.sin(theta)])
    can = start + 0.06 * d
    reset(world, robot, {"tomato_soup_can": PlanarPose(float(can[0]), float(can[1]), 0.0, 0.0)})
    scene = build_planning_scene(WORLD, [])
    z = MotionConfig().push_height + MotionConfig().approach_height
    r = solve_top_down_ik(scene.plant, scene.plant_context, scene.plant_context, scene.panda,
                          (*start, z), theta, q_seed=Q_READY)
    assert not r.success
    out = robot.push(float(start[0]), float(start[1]), theta)
    assert out.executed, out.reason
    world.advance(0.3)
    moved = np.array([world.planar_pose("tomato_soup_can").x, world.planar_pose("tomato_soup_can").y]) - can
    assert moved @ d > 0.02  # along the push direction


def test_an_apple_grasped_at_the_height_the_heightmap_proposes_stays_upright_in_the_jaw():
    # Taken 3 cm below its top, at its widest part, an apple turned over in the jaw while it
    # was lifted (a ball pinched at two points turns freely about the line through them) and
    # rolled off its goal when placed: an agent test episode was lost that way. The grasp is
    # that episode's (place and jaw yaw), at the height the heightmap's proposal gives now.
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
    from tamp_rearr.perception.segmentation import make_segmenter
    from tamp_rearr.policy.heuristic_actions import grasp_proposals

    apple = builtin_library()["apple"]
    world = World(WORLD, [apple])
    robot = PandaPrimitives(world, {"apple": apple}, WORLD, MotionConfig())
    reset(world, robot, {"apple": PlanarPose(0.5762, -0.2365, 0.0, -0.2356)})
    hm = make_heightmap(world.render(), HeightmapGrid.for_world(WORLD))
    (segment,) = make_segmenter("depth").segment(hm)
    z = grasp_proposals(hm, segment)[0].z
    out = robot.grasp(0.5750, -0.2354, z, 2.3376)
    assert out.held == "apple", out.reason
    assert np.degrees(world.tilt("apple")) < 20, (z, np.degrees(world.tilt("apple")))


def test_a_strawberry_pinched_by_the_soft_fingers_neither_turns_over_nor_rolls_off_where_it_is_placed():
    # With point contact everywhere the fingers held a fruit at one point each, and nothing
    # resisted its turning about the line between them: a strawberry grasped here turned over
    # by 129 degrees in the jaw and came to rest 8 cm from where it was placed. The fingers are
    # hydroelastic now (a contact patch, with friction against turning).
    from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
    from tamp_rearr.perception.segmentation import make_segmenter
    from tamp_rearr.policy.heuristic_actions import grasp_proposals

    assert WORLD.physics.contact_model == "hydroelastic_with_fallback"
    berry = builtin_library()["strawberry"]
    world = World(WORLD, [berry])
    robot = PandaPrimitives(world, {"strawberry": berry}, WORLD, MotionConfig())
    reset(world, robot, {"strawberry": PlanarPose(0.6, 0.0, 0.0, -1.0)})
    hm = make_heightmap(world.render(), HeightmapGrid.for_world(WORLD))
    (segment,) = make_segmenter("depth").segment(hm)
    grasp = grasp_proposals(hm, segment)[0]
    out = robot.grasp(grasp.x, grasp.y, grasp.z, grasp.theta)
    assert out.held == "strawberry", out.reason
    assert np.degrees(world.tilt("strawberry")) < 20
    out = robot.place(grasp.x - 0.15, grasp.y, grasp.theta)
    assert out.executed, out.reason
    world.advance(1.0)
    rest = world.planar_pose("strawberry")
    assert np.hypot(rest.x - (grasp.x - 0.15), rest.y - grasp.y) < 0.01
    assert np.degrees(world.tilt("strawberry")) < 20


@pytest.fixture(scope="module")
def propped():
    """A pudding box propped on a flat screwdriver's end, as they lay in a benchmark episode
    (Table 3, 20 objects, episode 0, at step 93): the box stands 5.8 deg off upright."""
    lib = builtin_library()
    models = {n: lib[n] for n in ("flat_screwdriver", "pudding_box")}
    world = World(WORLD, list(models.values()))
    return world, models, PandaPrimitives(world, models, WORLD, MotionConfig())


def _prop_up(world, robot):
    world.reset()
    robot.held = None
    for name, xyz, rpy in (("flat_screwdriver", [0.3489, -0.0206, -0.0017], [-0.0001, 0.0949, 1.9989]),
                           ("pudding_box", [0.3325, 0.0816, 0.003], [0.0988, -0.0226, -2.8477])):
        world.set_pose(name, RigidTransform(RollPitchYaw(rpy), xyz))
    world.advance(0.5)
    assert np.degrees(world.tilt("pudding_box")) == pytest.approx(5.8, abs=1.0)  # still propped


def test_a_grasp_that_would_drop_an_object_resting_on_it_is_refused_naming_where_that_one_is(propped):
    world, models, robot = propped
    _prop_up(world, robot)
    assert world.resting_on("flat_screwdriver") == ["pudding_box"]
    assert world.resting_on("pudding_box") == []  # it rests on the screwdriver, not the other way
    cand = grasp_candidates(models["flat_screwdriver"], world.planar_pose("flat_screwdriver"))[0]
    out = robot.grasp(cand.x, cand.y, cand.z, cand.theta)
    assert not out.executed and "pudding_box rests on flat_screwdriver" in out.reason
    (x, y), = out.rests_on_it
    box = world.planar_pose("pudding_box")
    assert np.hypot(x - box.x, y - box.y) < 0.02
    # Lifted anyway, the screwdriver takes the box's support away and the box falls flat (8.9
    # cm across then: wider than the jaw opens).
    out = robot.grasp(cand.x, cand.y, cand.z, cand.theta, disturb=True)
    assert out.executed and out.held == "flat_screwdriver", out.reason
    world.advance(0.5)
    assert np.degrees(world.tilt("pudding_box")) > 60


def test_a_push_that_would_slide_an_object_from_under_another_is_refused_naming_where_that_one_is(propped):
    world, models, robot = propped
    _prop_up(world, robot)
    sd = world.planar_pose("flat_screwdriver")
    theta = sd.yaw + np.pi / 2  # across the screwdriver, from 6 cm behind its middle
    x, y = sd.x - 0.06 * np.cos(theta), sd.y - 0.06 * np.sin(theta)
    before = {n: world.planar_pose(n) for n in models}
    out = robot.push(x, y, theta)
    assert not out.executed and "pudding_box rests on what the push meets (flat_screwdriver)" in out.reason
    (bx, by), = out.rests_on_it
    box = world.planar_pose("pudding_box")
    assert np.hypot(bx - box.x, by - box.y) < 0.02
    assert all(np.hypot(world.planar_pose(n).x - p.x, world.planar_pose(n).y - p.y) < 1e-4 for n, p in before.items())
    out = robot.push(x, y, theta, disturb=True)  # told to push anyway, it goes on to plan the push
    assert "rests on" not in out.reason, out.reason


def test_the_box_taken_off_first_leaves_the_screwdriver_free_to_grasp(propped):
    world, models, robot = propped
    _prop_up(world, robot)
    cand = grasp_candidates(models["pudding_box"], world.planar_pose("pudding_box"))[0]
    out = robot.grasp(cand.x, cand.y, cand.z, cand.theta)
    assert out.held == "pudding_box", out.reason
    assert robot.discard().executed
    assert world.resting_on("flat_screwdriver") == []


def test_a_placement_whose_approach_meets_a_tall_neighbour_says_a_neighbour_is_in_the_way(cell):
    # The agent asks for room only when told a neighbour is in the way; a pose above the spot
    # that only the clearance margin ruled out used to be reported as "IK infeasible".
    world, models, robot = cell
    reset(world, robot, {"foam_brick": PlanarPose(0.50, 0.10, 0.0, 0.0),
                         "mustard_bottle": PlanarPose(0.40, -0.15, 0.0, 0.0)})
    out = grasp_object(robot, models, world, "foam_brick")
    assert out.held == "foam_brick", out.reason
    jaw = np.array([-np.sin(out.grasp_yaw), np.cos(out.grasp_yaw)])  # the hand is widest along the jaw
    x, y = np.array([0.40, -0.15]) + 0.05 * jaw
    out = robot.place(float(x), float(y), out.grasp_yaw)
    assert not out.executed and "neighbour is in the way" in out.reason, out.reason
    assert robot.held == "foam_brick"
    world.advance(0.3)
    assert world.tilt("mustard_bottle") < 0.05


@pytest.fixture(scope="module")
def banana_cell():
    lib = builtin_library()
    models = {n: lib[n] for n in ("banana", "pudding_box", "plum", "mustard_bottle")}
    world = World(WORLD, list(models.values()))
    return world, PandaPrimitives(world, models, WORLD, MotionConfig())


def test_a_banana_held_by_its_end_is_set_down_at_its_goal_not_dropped_onto_its_back(banana_cell, monkeypatch):
    # A benchmark episode's end grasp (Table 3, 10 objects, accessibility graph, episode 13,
    # step 121): held 4.6 cm from its middle, the banana pivots some 50 degrees in the jaw. Let
    # go from where its low end clears the table, it fell onto its back across the pudding
    # box beside its goal (105 degrees from its resting pose) and no grasp held it after. Set
    # down, it lands the way it lay, near where the placement meant it. The episode's grasp,
    # placement and neighbours (as they stood at that step).
    world, robot = banana_cell
    before = PlanarPose(0.4722, -0.1358, 0.0, 1.988)
    neighbours = {"pudding_box": PlanarPose(0.4886, 0.1053, 0.0, -1.0391), "plum": PlanarPose(0.3805, 0.1345, 0.0, -2.3194),
                  "mustard_bottle": PlanarPose(0.556, 0.1125, 0.0, -1.029)}
    grasp, place = (0.4590, -0.0924, 0.012, 2.1918), (0.438, 0.096, 7.2969)

    def grasp_and_place():
        reset(world, robot, {"banana": before, **neighbours})
        out = robot.grasp(*grasp)
        assert out.held == "banana", out.reason
        # Where the placement means the banana to lie: as it lay in the jaw's frame at the pick-up.
        turn = place[2] - out.grasp_yaw
        c, s = np.cos(turn), np.sin(turn)
        dx, dy = before.x - grasp[0], before.y - grasp[1]
        intended = (place[0] + c * dx - s * dy, place[1] + s * dx + c * dy)
        assert np.degrees(world.tilt("banana")) > 30  # it hangs pivoted in the jaw
        out = robot.place(*place)
        assert out.executed, out.reason
        world.advance(0.5)
        p = world.planar_pose("banana")
        return np.degrees(world.tilt("banana")), np.hypot(p.x - intended[0], p.y - intended[1])

    tilt, off = grasp_and_place()
    assert tilt < 45 and off < 0.05, (tilt, off)
    # Without the set-down (let go from the clearance height, as before) it lands on its back:
    # the check above is this scene's, not a lucky one.
    monkeypatch.setattr(PandaPrimitives, "_set_down", lambda self, *a, **k: None)
    tilt, _ = grasp_and_place()
    assert tilt > 90, tilt


@pytest.fixture(scope="module")
def mug_cell():
    lib = builtin_library()
    models = {n: lib[n] for n in ("mug", "foam_brick", "rubiks_cube", "cup_a", "cup_d")}
    world = World(WORLD, list(models.values()))
    return world, PandaPrimitives(world, models, WORLD, MotionConfig())


def test_a_placement_that_would_set_the_held_mug_on_a_neighbours_edge_is_refused(mug_cell):
    # Table 3, 10 objects, position graph, episode 15 (steps 28-31): a mug held by its rim,
    # placed where the planning scene had it 1 mm into a foam brick's edge (the 2 mm the table
    # is allowed), came down on the brick's top, turned in the jaw and toppled. That placement
    # is refused now; the agent's turned one, clear of the brick, sets the mug down standing.
    world, robot = mug_cell
    reset(world, robot, {"mug": PlanarPose(0.4518, -0.0899, 0.0, -2.015),
                         "foam_brick": PlanarPose(0.548, 0.207, 0.0, -0.9538),
                         "rubiks_cube": PlanarPose(0.4446, 0.2078, 0.0, 0.6244),
                         "cup_a": PlanarPose(0.6457, 0.04, 0.0, -2.2381), "cup_d": PlanarPose(0.6465, 0.206, 0.0, 2.1123)})
    out = robot.grasp(0.417, -0.0937, 0.070, 4.7124)
    assert out.held == "mug", out.reason
    out = robot.place(0.534, 0.104, 0.3927)
    assert not out.executed and "neighbour is in the way" in out.reason, out.reason
    assert robot.held == "mug"
    out = robot.place(0.5447, 0.1069, 0.7418)
    assert out.executed, out.reason
    world.advance(0.5)
    assert robot.held is None and np.degrees(world.tilt("mug")) < 10
    assert np.degrees(world.tilt("foam_brick")) < 5

def test_a_grasp_whose_fingertips_land_on_top_of_the_object_stops_its_descent(cell):
    # The jaw turned to close along a standing sugar box's 17.6 cm length (it opens 8 cm): the
    # fingertips come down on the box's top. The soft fingers touch objects through contact
    # surfaces, not point pairs; the force they feel must count, or the arm presses the box
    # into the table with its full gains.
    world, models, robot = cell
    reset(world, robot, {"sugar_box": PlanarPose(0.50, 0.0, 0.0, 0.0)})
    cand = grasp_candidates(models["sugar_box"], world.planar_pose("sugar_box"))[0]
    out = robot.grasp(cand.x, cand.y, cand.z, cand.theta + np.pi / 2)
    assert out.executed and out.held is None
    assert "landed on top" in out.reason, out.reason
    world.advance(0.3)
    after = world.planar_pose("sugar_box")
    assert world.tilt("sugar_box") < np.radians(5) and np.hypot(after.x - 0.50, after.y) < 0.01


@pytest.fixture(scope="module")
def pudding_cell():
    lib = builtin_library()
    models = {n: lib[n] for n in ("pudding_box", "flat_screwdriver", "rubiks_cube")}
    world = World(WORLD, list(models.values()))
    return world, PandaPrimitives(world, models, WORLD, MotionConfig())


def test_a_tall_thin_object_is_not_let_go_on_top_of_a_neighbour_it_would_come_down_on(pudding_cell, monkeypatch):
    # Table 3, 20 objects, accessibility graph, episode 0 (at 534ed6c and b9beea1): a pudding box
    # standing 8.9 cm tall on its 3.6 cm side, placed where its footprint met a flat
    # screwdriver's shaft, was let go 2 cm up, came down on the shaft, leaned on a finger and
    # fell over when the hand left. Lying on its face it is wider than the jaw; it was pushed
    # about until the agent gave up on it. That placement is refused now.
    import tamp_rearr.motion.primitives as primitives

    world, robot = pudding_cell

    def grasp_and_place(x, y):
        reset(world, robot, {"pudding_box": PlanarPose(0.6134, -0.0587, 0.0, 2.6725),
                             "flat_screwdriver": PlanarPose(0.3471, -0.0212, 0.0, 2.0284),
                             "rubiks_cube": PlanarPose(0.29, 0.0031, 0.0, 0.2928)})
        assert robot.grasp(0.6125, -0.0593, 0.059, 2.8872).held == "pudding_box"
        out = robot.place(x, y, 3.6726)
        world.advance(0.5)
        return out, np.degrees(world.tilt("pudding_box"))

    out, _ = grasp_and_place(0.326, 0.080)
    assert not out.executed and "would come down on it" in out.reason, out.reason
    out, tilt = grasp_and_place(0.326, 0.140)  # 6 cm on, clear of the shaft: set down upright
    assert out.executed and tilt < 3, (out.reason, tilt)
    # Let go above the shaft, as before (the release point rising to clear the held box), it
    # comes to rest leaning on it (here; in the episode it went on over): the refusal is this
    # scene's, not a lucky one.
    monkeypatch.setattr(primitives, "TIPS_OVER_RATIO", np.inf)
    monkeypatch.setattr(primitives, "PLACE_HELD_CLEARANCE", -0.05)
    out, tilt = grasp_and_place(0.326, 0.080)
    assert out.executed and tilt > 5, (out.reason, tilt)


def test_what_tips_over_is_read_from_how_an_object_stands_not_how_it_hangs_in_the_jaw():
    # A flat screwdriver pivoted in the jaw hangs 15 cm tall; read from its pose there, it was
    # taken for a tall thin object and its placement beside a plum was refused (Table 3, 20
    # objects, position graph, episode 0 at 1f7c7ea).
    from tamp_rearr.motion.primitives import tips_over

    lib = builtin_library()
    assert tips_over(lib["pudding_box"]) and tips_over(lib["mustard_bottle"])  # 8.9 cm on 3.6, 17.5 on 5
    assert not any(tips_over(lib[n]) for n in ("flat_screwdriver", "phillips_screwdriver", "mug", "foam_brick",
                                                "rubiks_cube", "banana"))

