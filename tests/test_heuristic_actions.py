"""The image-geometry grasp/push baseline on synthetic heightmaps (no simulator)."""

from dataclasses import replace

import numpy as np
import pytest

from tamp_rearr.config import WorldConfig
from tamp_rearr.perception.heightmap import Heightmap, HeightmapGrid
from tamp_rearr.perception.segmentation import describe
from tamp_rearr.policy.heuristic_actions import JAW_LIMIT, YAW_DODGE, grasp_proposals


def box_scene(width, length, height, x=0.5, y=0.0, yaw=0.3):
    grid = HeightmapGrid.for_world(WorldConfig())
    gx, gy = grid.to_world(*np.indices(grid.shape))
    u = (gx - x) * np.cos(yaw) + (gy - y) * np.sin(yaw)  # along the box's length
    v = -(gx - x) * np.sin(yaw) + (gy - y) * np.cos(yaw)
    mask = (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2)
    h = np.where(mask, height, 0.0).astype(np.float32)
    hm = Heightmap(grid, np.zeros((*grid.shape, 3), np.uint8), h, np.zeros(grid.shape, np.int32))
    return hm, describe(0, mask, hm)


def _angle_diff(a, b):  # parallel-jaw angles: theta and theta + pi are the same grasp
    return abs((a - b + np.pi / 2) % np.pi - np.pi / 2)


def test_a_narrow_box_is_grasped_across_its_width_then_with_the_jaw_turned_to_dodge_a_neighbour():
    hm, seg = box_scene(0.035, 0.110, 0.089, yaw=0.3)
    props = grasp_proposals(hm, seg)
    first = props[0]
    assert first.why == "minor axis" and _angle_diff(first.theta, 0.3) < np.radians(3)
    assert first.z == pytest.approx(0.089 - 0.03, abs=0.005)  # 3 cm below the top
    turned = [p for p in props if p.why.startswith("minor axis turned")]
    assert sorted(round(float(np.degrees(_angle_diff(p.theta, first.theta)))) for p in turned) == \
        [round(np.degrees(YAW_DODGE))] * 2


def test_the_jaw_is_not_turned_where_a_turned_jaw_would_not_clear_the_object():
    hm, seg = box_scene(0.070, 0.150, 0.05)  # 7 cm: fits the jaw only straight across
    props = grasp_proposals(hm, seg)
    assert props[0].why == "minor axis"
    assert not any(p.why.startswith("minor axis turned") for p in props)


def ring_scene(outer_d, height, wall=0.006, floor=0.006, x=0.5, y=0.0):
    """A mug or bowl seen from above: a round wall on a thin floor."""
    grid = HeightmapGrid.for_world(WorldConfig())
    gx, gy = grid.to_world(*np.indices(grid.shape))
    r = np.hypot(gx - x, gy - y)
    mask = r <= outer_d / 2
    h = np.where(r <= outer_d / 2 - wall, floor, height)
    h = np.where(mask, h, 0.0).astype(np.float32)
    hm = Heightmap(grid, np.zeros((*grid.shape, 3), np.uint8), h, np.zeros(grid.shape, np.int32))
    return hm, describe(0, mask, hm)


def test_an_object_wider_than_the_jaw_is_taken_by_its_rim_only_when_it_is_hollow():
    # A solid box wider than the jaw every way: rim grasps would land the fingertips on its top
    # (11 of 22 grasps in a 17-object benchmark episode did), so nothing is proposed and the
    # selector pushes it instead.
    hm, seg = box_scene(JAW_LIMIT + 0.03, 0.15, 0.05)
    assert grasp_proposals(hm, seg) == []
    hm, seg = ring_scene(0.10, 0.08)  # a mug-like ring 10 cm across: straddle its wall
    props = grasp_proposals(hm, seg)
    assert len(props) == 8 and {p.why for p in props} == {"rim"}
    assert all(abs(np.hypot(p.x - 0.5, p.y) - (0.05 - 0.006)) < 0.004 for p in props)
    # Around the rim every 45 degrees, the four sides first; the jaw closes across the wall.
    around = [np.degrees(np.arctan2(p.y, p.x - 0.5)) % 360 for p in props]
    assert [round(a / 45) * 45 % 360 for a in around] == [180, 90, 270, 0, 135, 45, 225, 315]
    assert all(_angle_diff(p.theta, np.radians(a) + np.pi / 2) < np.radians(3) for p, a in zip(props, around))


def test_a_grasp_whose_finger_would_come_down_on_the_object_itself_is_refused():
    from tamp_rearr.policy.heuristic_actions import Proposal, fingers_land_on

    hm, seg = box_scene(0.035, 0.12, 0.05, yaw=0.0)  # along world x; the jaw closes along y
    across = Proposal("GRASP", 0.5, 0.0, 0.02, 0.0, "test")
    assert not fingers_land_on(hm, seg.mask, across)
    # The same object with a knob on its side where the +y finger goes down (its own surface).
    grid = hm.grid
    gx, gy = grid.to_world(*np.indices(grid.shape))
    knob = (np.abs(gx - 0.5) < 0.006) & (gy > 0.0) & (gy < 0.055)
    hm.height[knob] = 0.05
    assert fingers_land_on(hm, seg.mask | knob, across)
    # A neighbour there is not the object: the motion planner checks neighbours.
    assert not fingers_land_on(hm, seg.mask, across)


def test_a_tall_thin_box_is_pushed_along_its_length_not_over_its_narrow_side():
    from tamp_rearr.policy.heuristic_actions import push_proposals

    hm, seg = box_scene(0.035, 0.110, 0.089, yaw=1.2)  # a pudding box on its side
    pushes = push_proposals(hm, seg)
    # Every push more than 30 deg off its length is flagged and ranked behind those along it.
    safe = [p for p in pushes if _angle_diff(p.theta, 1.2) <= np.radians(30)]
    assert len(safe) == 4 and pushes[:4] == safe and not any("may tip" in p.why for p in safe)
    assert all("may tip" in p.why for p in pushes[4:])
    hm, seg = box_scene(0.035, 0.110, 0.020, yaw=1.2)  # the same footprint, flat: any way will do
    assert not any("may tip" in p.why for p in push_proposals(hm, seg))


def test_an_object_standing_taller_than_a_mustard_bottle_is_not_pushed():
    from tamp_rearr.config import TOPPLE_HEIGHT
    from tamp_rearr.policy.heuristic_actions import push_proposals

    hm, seg = box_scene(0.06, 0.09, 0.19, yaw=0.0)  # a standing mustard bottle's size
    assert TOPPLE_HEIGHT < 0.19 and push_proposals(hm, seg) == []
    hm, seg = box_scene(0.06, 0.09, 0.06, yaw=0.0)  # the same footprint, lying down
    assert len(push_proposals(hm, seg)) == 8


def test_grasps_that_cannot_be_planned_go_through_every_proposal_before_a_push():
    from tamp_rearr.policy.action_selection import MAX_GRASP_FAILURES, HeuristicActions, ObjectHistory

    hm, seg = box_scene(0.035, 0.110, 0.089)
    n = len(grasp_proposals(hm, seg))
    assert n > MAX_GRASP_FAILURES
    sel, history = HeuristicActions(), ObjectHistory()
    seen = []
    for _ in range(n):
        p, _ = sel.decide(hm, None, seg, history)
        seen.append(p.why)
        history.plan_failures += 1
    assert len(set(seen)) == n  # each proposal once, in turn
    assert sel.decide(hm, None, seg, history)[0].kind == "PUSH"
    # Grasps that went down and came back empty: a push after three.
    history = ObjectHistory(grasp_failures=MAX_GRASP_FAILURES)
    assert sel.decide(hm, None, seg, history)[0].kind == "PUSH"


def test_pushes_towards_the_edge_of_view_are_not_offered():
    # In 16-20-object episodes, pushes next to the workspace's far edge shoved a sugar box off
    # the table, and pushes ranked last but taken anyway shoved objects out of view. A box 4 cm
    # from the far edge (x = 0.70): no push heads that way.
    from tamp_rearr.policy.heuristic_actions import push_proposals

    hm, seg = box_scene(0.05, 0.05, 0.05, x=0.635, y=0.0, yaw=0.0)
    pushes = push_proposals(hm, seg)
    assert len(pushes) == 5 and not any(np.cos(p.theta) > 0.5 for p in pushes)  # the three with +x in them
    # In the middle of the table, all eight directions are offered.
    hm, seg = box_scene(0.05, 0.05, 0.05, x=0.47, y=0.0, yaw=0.0)
    assert len(push_proposals(hm, seg)) == 8


def test_pushes_that_could_not_be_planned_are_not_offered_again_in_the_same_scene():
    # In a 16-20-object episode three pushes the hand could not make (a tall neighbour beside
    # each stroke) were offered in turn, over and over, while five others were never tried.
    from tamp_rearr.policy.action_selection import HeuristicActions, ObjectHistory

    hm, seg = box_scene(0.05, 0.05, 0.05)
    selector, history = HeuristicActions(), ObjectHistory()
    offered = []
    for _ in range(8):
        push, _ = selector.decide(hm, None, seg, history, force="PUSH")
        assert push is not None
        offered.append((push.x, push.y, push.theta))
        history.failed_pushes.append(offered[-1])
    assert len(set(offered)) == 8  # every direction once
    assert selector.decide(hm, None, seg, history, force="PUSH")[0] is None


def test_an_object_cut_off_by_the_edge_of_view_is_grasped_with_the_jaw_closing_along_that_edge():
    # A lemon at the far edge (x = 0.70), its long side along x cut short by the heightmap's
    # edge: it looks narrower along x than it is, and its centre looks nearer. A jaw closing
    # along x landed on it and shoved it out of view; closing along y (the edge) is safe.
    hm, seg = box_scene(0.054, 0.068, 0.054, x=0.685, y=-0.12, yaw=0.0)
    assert seg.mask[:, -1].any()  # cut off by the far edge
    props = grasp_proposals(hm, seg)
    assert props, "a jaw closing along the edge fits across the 5.4 cm side"
    assert all(abs(np.sin(p.theta)) <= 0.5 for p in props)  # closing (sin t, -cos t) near +-y
    hm, seg = box_scene(0.054, 0.068, 0.054, x=0.60, y=-0.12, yaw=0.0)  # well inside: any way that fits
    assert any(abs(np.sin(p.theta)) > 0.9 for p in grasp_proposals(hm, seg))


def test_a_box_cut_off_by_the_edge_of_view_is_grasped_across_a_side_it_shows_whole():
    # A pudding box standing on its 3.5 cm side, turned 121 deg, its corner 2 mm past the near
    # edge (x = 0.25): only jaws closing along that edge were allowed, across which it is 11 cm
    # long, so it had no grasp and was left on the table (Table 3, 20 objects, graph none,
    # episode 1 at 1baf4ae). Both of its long faces are seen away from the edge.
    yaw = np.radians(121.4)
    hm, seg = box_scene(0.035, 0.110, 0.089, x=0.2917, y=-0.0755, yaw=yaw)
    assert seg.mask[:, 0].any()  # cut off by the near edge
    props = grasp_proposals(hm, seg)
    assert props and _angle_diff(props[0].theta, yaw) < np.radians(3), props  # across the 3.5 cm side
    # Closing across the lemon's cut-short side stays out (the test above), and so does a jaw
    # closing along the box's length when most of it is out of view.
    hm, seg = box_scene(0.035, 0.110, 0.089, x=0.24, y=-0.0755, yaw=0.0)
    props = grasp_proposals(hm, seg)
    assert props and all(_angle_diff(p.theta, 0.0) < np.radians(20) for p in props), props


def test_a_tall_object_that_reaches_the_edge_only_by_its_shadow_is_not_taken_for_cut_off():
    # A standing mustard bottle 2 cm inside the near edge (x = 0.25): the heightmap fills the
    # shadow it casts away from the camera from its top, so its segment runs to the edge, but
    # the camera saw none of those cells. Taken for cut off, it had no grasp at all (closing
    # along the edge means across its 8.5 cm side), and it was left on the table.
    from dataclasses import replace

    hm, _ = box_scene(0.050, 0.085, 0.175, x=0.295, y=0.16, yaw=np.pi / 2)
    gx, gy = hm.grid.to_world(*np.indices(hm.grid.shape))
    shadow = (gx < 0.272) & (np.abs(gy - 0.16) <= 0.0425)  # from the bottle's near side to the edge
    height = np.where(shadow, 0.175, hm.height).astype(np.float32)
    hm = replace(hm, height=height, observed=~shadow)
    seg = describe(0, height > 0.01, hm)
    assert seg.mask[:, 0].any()  # the segment, shadow and all, reaches the edge
    props = grasp_proposals(hm, seg)
    assert props and abs(np.sin(props[0].theta)) > 0.9, props  # across its 5 cm side, closing along x
    # Seen all the way to the edge, it is cut off: only grasps closing along the edge.
    seen = replace(hm, observed=np.ones(hm.grid.shape, bool))
    assert all(abs(np.sin(p.theta)) <= 0.5 for p in grasp_proposals(seen, describe(0, height > 0.01, seen)))


def test_a_push_whose_closed_fingers_would_come_down_on_a_neighbour_ranks_last():
    from tamp_rearr.policy.heuristic_actions import push_proposals

    hm, seg = box_scene(0.05, 0.05, 0.04, x=0.5, y=0.0, yaw=0.0)
    free = push_proposals(hm, seg)
    # A flat neighbour (2 cm) just behind the box's -x side: where a push along +x starts.
    grid = hm.grid
    gx, gy = grid.to_world(*np.indices(grid.shape))
    hm.height[(np.abs(gx - (0.5 - 0.025 - 0.03)) < 0.012) & (np.abs(gy - 0.02) < 0.01)] = 0.02
    blocked = push_proposals(hm, seg)
    def rank_of_push_along_x(pushes):
        return next(i for i, p in enumerate(pushes) if abs(np.cos(p.theta) - 1.0) < 1e-6)

    assert rank_of_push_along_x(free) <= 2  # one of the first three offered
    assert rank_of_push_along_x(blocked) >= len(blocked) - 2  # among the last two


def dome_scene(diameter, height, x=0.5, y=0.0):
    """A fruit seen from above: the upper half of an ellipsoid, its middle at half its height."""
    grid = HeightmapGrid.for_world(WorldConfig())
    gx, gy = grid.to_world(*np.indices(grid.shape))
    r2 = ((gx - x) ** 2 + (gy - y) ** 2) / (diameter / 2) ** 2
    mask = r2 <= 1.0
    h = np.where(mask, height / 2 + height / 2 * np.sqrt(np.clip(1.0 - r2, 0.0, 1.0)), 0.0).astype(np.float32)
    hm = Heightmap(grid, np.zeros((*grid.shape, 3), np.uint8), h, np.zeros(grid.shape, np.int32))
    return hm, describe(0, mask, hm)


def test_a_round_fruit_is_grasped_above_its_middle_and_a_box_three_centimetres_below_its_top():
    # Pinched at its widest part, an apple turned over in the jaw (nothing stops a ball turning
    # about the line through two point contacts) and rolled off its goal when placed.
    from tamp_rearr.policy.heuristic_actions import FINGERTIP_BELOW_TCP

    hm, seg = dome_scene(0.075, 0.07)
    first = grasp_proposals(hm, seg)[0]
    assert first.z - FINGERTIP_BELOW_TCP > 0.035 + 0.004  # the pads' lower edge above the middle
    assert first.z < 0.07 - 0.005  # and still on the fruit
    hm, seg = box_scene(0.06, 0.06, 0.07)
    assert grasp_proposals(hm, seg)[0].z == pytest.approx(0.07 - 0.03, abs=0.003)


def test_a_small_round_fruit_is_grasped_with_the_pads_straddling_its_middle():
    # Pinched above its middle, a plum (5.2 cm) crept down between the fingers and shot out of
    # the jaw while it was carried (two in twenty 3-7-object episodes; a lemon the same way in a
    # 16-20-object one). A fruit narrower than 6 cm is taken with the pads' lower edge a
    # little below its middle, so their flat faces hold it at its widest.
    from tamp_rearr.policy.heuristic_actions import FINGERTIP_BELOW_TCP

    hm, seg = dome_scene(0.052, 0.050)
    first = grasp_proposals(hm, seg)[0]
    lower_edge = first.z - FINGERTIP_BELOW_TCP
    assert 0.025 - 0.004 < lower_edge < 0.025  # just below the middle (half its height)


def _add_box(hm, x, y, sx, sy, height):
    """A neighbour: an axis-aligned box of the given size and height put into the heightmap."""
    gx, gy = hm.grid.to_world(*np.indices(hm.grid.shape))
    hm.height[(np.abs(gx - x) <= sx / 2) & (np.abs(gy - y) <= sy / 2)] = height


def test_a_grasp_whose_fingers_or_hand_would_meet_a_tall_neighbour_is_offered_after_one_clear_of_it():
    # In 16-20-object clutter the first grasp of 29 of 51 objects could not be planned: a finger
    # or the hand against a neighbour. A fruit 6 cm across, alone, is first grasped with the jaw
    # closing along world x; with a standing box 1 cm beyond it on either side along x, where
    # the fingers would go down, the jaw closing along y (the hand between the boxes) is first.
    from tamp_rearr.policy.heuristic_actions import neighbour_in_the_way

    hm, seg = dome_scene(0.060, 0.055, x=0.5, y=0.0)
    alone = grasp_proposals(hm, seg)[0]
    assert abs(np.sin(alone.theta)) > 0.9  # closing along (sin t, -cos t): world x
    for side in (1.0, -1.0):
        _add_box(hm, 0.5 + side * 0.06, 0.0, 0.04, 0.12, 0.17)
    props = grasp_proposals(hm, seg)
    assert neighbour_in_the_way(hm, seg.mask, alone)
    first = props[0]
    assert not neighbour_in_the_way(hm, seg.mask, first)
    assert abs(np.cos(first.theta)) > 0.9  # closing along world y
    blocked = [p for p in props if neighbour_in_the_way(hm, seg.mask, p)]
    assert blocked and props[-len(blocked):] == blocked  # the blocked ones are still offered, last


def test_a_grasp_near_the_bin_is_taken_with_the_hand_along_the_bin_not_reaching_over_its_wall():
    # The hand is 21 cm long along the jaw's closing line. At the workspace's edge nearest the
    # bin (y = -0.30; the bin's 18 cm wall stands at y = -0.38), a jaw closing along y puts the
    # hand's end over the wall, where it cannot come down; closing along x it clears the wall.
    from tamp_rearr.policy.heuristic_actions import neighbour_in_the_way

    fixtures = WorldConfig().fixtures_from_above()
    hm, seg = box_scene(0.05, 0.06, 0.04, x=0.5, y=-0.27, yaw=0.0)  # narrower along y: closes along y
    assert not neighbour_in_the_way(hm, seg.mask, grasp_proposals(hm, seg)[0])  # no bin: as before
    assert neighbour_in_the_way(hm, seg.mask, grasp_proposals(hm, seg)[0], fixtures)
    first = grasp_proposals(hm, seg, fixtures)[0]
    assert not neighbour_in_the_way(hm, seg.mask, first, fixtures)
    assert abs(np.sin(first.theta)) > 0.9  # closing (sin t, -cos t) along x


def test_a_push_whose_hand_would_sweep_a_tall_neighbour_beside_the_stroke_ranks_behind_the_others():
    from tamp_rearr.policy.heuristic_actions import push_proposals

    hm, seg = box_scene(0.05, 0.05, 0.04, x=0.5, y=0.0, yaw=0.0)
    # A standing box 7 cm beside the +x stroke's line: the fingers pass it, the hand's body
    # (6 cm up, 10 cm either side of the line) would not. (Lower than TOPPLE_HEIGHT, so the
    # push along +45 degrees that shoves the box into it is still offered.)
    _add_box(hm, 0.58, 0.075, 0.04, 0.04, 0.10)
    pushes = push_proposals(hm, seg)
    along_x = next(p for p in pushes if abs(np.cos(p.theta) - 1.0) < 1e-6)
    assert "sweep a neighbour" in along_x.why
    swept = ["sweep" in p.why for p in pushes]
    assert not all(swept) and swept == sorted(swept)  # every clear push before every swept one


def test_the_pushes_offered_are_measured_for_the_scenarios_push_stroke():
    # A scenario that lengthens motion.push_length must not be offered pushes that its longer
    # stroke would carry out of view. In the middle of the table (x = 0.47) all eight directions
    # fit a 10 cm stroke; a 20 cm stroke runs out of room towards the near and far edges (x).
    from dataclasses import replace

    from tamp_rearr.config import MotionConfig
    from tamp_rearr.policy.action_selection import ObjectHistory, make_action_selector

    hm, seg = box_scene(0.05, 0.05, 0.05, x=0.47, y=0.0, yaw=0.0)
    grid = hm.grid
    for length, offered in ((0.10, 8), (0.20, 6)):
        selector = make_action_selector("heuristic", None, grid, motion=replace(MotionConfig(), push_length=length))
        history, seen = ObjectHistory(), set()
        while (push := selector.decide(hm, None, seg, history, force="PUSH")[0]) is not None:
            seen.add(round(float(push.theta), 3))
            history.failed_pushes.append((push.x, push.y, push.theta))
        assert len(seen) == offered, length


def test_no_push_is_offered_that_would_shove_the_object_into_one_at_its_goal():
    # 3-7 objects, swap episode 2: a pudding box pushed with no room ahead tipped a mustard
    # bottle standing on its goal spot, and the episode was lost. Here a standing object at its
    # goal is off the push's centre line (which a free-length check along it misses) but in the
    # box's path along +x.
    from tamp_rearr.policy.action_selection import HeuristicActions, ObjectHistory
    from tamp_rearr.policy.heuristic_actions import push_proposals

    hm, seg = box_scene(0.05, 0.05, 0.04, x=0.5, y=0.0, yaw=0.0)
    _add_box(hm, 0.575, 0.035, 0.04, 0.04, 0.10)  # lower than TOPPLE_HEIGHT: only its being home counts
    gx, gy = hm.grid.to_world(*np.indices(hm.grid.shape))
    home = (np.abs(gx - 0.575) <= 0.02) & (np.abs(gy - 0.035) <= 0.02)

    def directions(pushes):
        return {round(float(np.degrees(p.theta))) % 360 for p in pushes}

    assert directions(push_proposals(hm, seg)) == set(range(0, 360, 45))  # not known to be home
    kept = directions(push_proposals(hm, seg, protected=home))
    assert 0 not in kept and 45 not in kept  # along +x and +x+y the box would meet it
    assert {90, 180, 270, 315} <= kept  # clear of it
    selector, history = HeuristicActions(), ObjectHistory()
    for history.pushes in range(6):
        push, _ = selector.decide(hm, None, seg, history, force="PUSH", protected=home)
        assert round(float(np.degrees(push.theta))) % 360 in kept


def _is_end_grasp(p) -> bool:
    import re

    return re.match(r"minor axis, [+-]0\.(55|70|85)", p.why) is not None


def test_a_long_object_boxed_in_about_its_middle_is_offered_grasps_nearer_its_ends():
    # 16-20 selective episode 1: a lying marker with an apple beside its middle had no grasp the
    # planner could reach at its centre or 1.5 cm either side, and it stayed on the table.
    from tamp_rearr.policy.heuristic_actions import END_INSET, neighbour_in_the_way

    hm, seg = box_scene(0.025, 0.124, 0.019, x=0.5, y=0.0, yaw=0.0)  # along world x
    assert not any(_is_end_grasp(p) for p in grasp_proposals(hm, seg))  # alone: not needed
    _add_box(hm, 0.525, 0.065, 0.06, 0.06, 0.07)  # an apple-sized neighbour beside its middle, +x of centre
    props = grasp_proposals(hm, seg)
    first = props[0]
    assert _is_end_grasp(first) and not neighbour_in_the_way(hm, seg.mask, first)
    assert first.x < 0.5 - 0.03  # nearer the end away from the neighbour
    assert abs(first.x - 0.5) <= 0.062 - END_INSET and abs(first.y) < 0.003  # the pads still on the marker
    # The grasps nearer the centre are still offered, ahead of the end grasps found in the way.
    standard = [i for i, p in enumerate(props) if p.why in ("minor axis", "minor axis, -0.25", "minor axis, +0.25")]
    blocked_ends = [i for i, p in enumerate(props) if _is_end_grasp(p) and neighbour_in_the_way(hm, seg.mask, p)]
    assert len(standard) == 3 and blocked_ends and max(standard) < min(blocked_ends)


def test_a_short_object_boxed_in_is_not_offered_end_grasps():
    hm, seg = box_scene(0.04, 0.06, 0.04, x=0.5, y=0.0, yaw=0.0)
    _add_box(hm, 0.5, 0.07, 0.08, 0.04, 0.15)
    _add_box(hm, 0.5, -0.07, 0.08, 0.04, 0.15)
    assert not any(_is_end_grasp(p) for p in grasp_proposals(hm, seg))


def test_no_push_is_offered_that_would_shove_the_object_into_a_tall_neighbour():
    # 16-20 selective episode 2: a sugar box pushed with no room ahead knocked a standing mustard
    # bottle over, which then lay wider than the jaw and stayed on the table.
    from tamp_rearr.config import TOPPLE_HEIGHT
    from tamp_rearr.policy.heuristic_actions import push_proposals

    def directions(pushes):
        return {round(float(np.degrees(p.theta))) % 360 for p in pushes}

    hm, seg = box_scene(0.05, 0.05, 0.04, x=0.5, y=0.0, yaw=0.0)
    _add_box(hm, 0.56, 0.0, 0.05, 0.06, TOPPLE_HEIGHT - 0.02)  # a can just ahead along +x
    assert 0 in directions(push_proposals(hm, seg))  # shoved on: allowed
    _add_box(hm, 0.56, 0.0, 0.05, 0.06, TOPPLE_HEIGHT + 0.05)  # a standing bottle there instead
    kept = directions(push_proposals(hm, seg))
    assert 0 not in kept and {135, 180, 225} <= kept


def test_a_neighbour_standing_tall_for_its_width_is_one_a_push_would_tip_over():
    # Table 3, 20 objects, episode 10 at 1baf4ae: an apple pushed into a sugar box standing on
    # its side tipped it onto its face, wider than the jaw, under two graphs. The width is
    # the seen part's narrowest, whichever way the object is turned.
    from tamp_rearr.policy.heuristic_actions import topples_when_pushed_into

    def standing(width, length, height, yaw=0.7):
        return topples_when_pushed_into(box_scene(width, length, height, yaw=yaw)[1])

    assert standing(0.038, 0.175, 0.089) and standing(0.038, 0.175, 0.089, yaw=-1.2)  # sugar box on its side
    assert standing(0.035, 0.110, 0.089)  # pudding box
    assert not standing(0.050, 0.097, 0.0815)  # potted meat can
    assert not standing(0.050, 0.075, 0.050)  # foam brick
    assert not standing(0.073, 0.085, 0.028)  # gelatin box lying flat
    assert not standing(0.012, 0.12, 0.020)  # a lying marker: narrow, but lower than the fingers' contact
    seg = box_scene(0.038, 0.175, 0.089)[1]
    assert seg.narrowest == pytest.approx(0.038, abs=0.005)
    assert not topples_when_pushed_into(replace(seg, narrowest=None))  # not measured: not assumed


def test_a_grasp_whose_jaw_would_close_on_a_neighbour_lying_beside_the_object_is_not_offered():
    # 16-20 selective episode 7: a grasp across the middle of a lying phillips screwdriver, the
    # flat screwdriver (a target) lying beside it inside the open jaw, lifted the flat one, and
    # it went to the bin as the phillips. A 22 cm tool, and another's 1.2 cm shaft lying along
    # it 3 cm off, centre to centre: inside the open jaw, clear of where the fingers come down.
    from tamp_rearr.policy.action_selection import HeuristicActions, ObjectHistory
    from tamp_rearr.policy.heuristic_actions import _others, closes_on_another, neighbour_in_the_way

    hm, seg = box_scene(0.03, 0.22, 0.027, x=0.5, y=0.0, yaw=0.0)  # along world x
    alone = grasp_proposals(hm, seg)
    assert alone[0].why == "minor axis" and not closes_on_another(hm, _others(hm, seg.mask), alone[0])
    _add_box(hm, 0.5, 0.03, 0.22, 0.012, 0.015)
    assert not neighbour_in_the_way(hm, seg.mask, alone[0])  # the fingers would clear the shaft
    others = _others(hm, seg.mask)
    assert closes_on_another(hm, others, alone[0])
    assert not any(closes_on_another(hm, others, p) for p in grasp_proposals(hm, seg))
    action, _ = HeuristicActions().decide(hm, hm, seg, ObjectHistory())
    assert action is not None and action.kind == "PUSH"  # parted first
    # A neighbour beyond the open fingers is not caught: the straight grasp is offered first.
    hm, seg = box_scene(0.03, 0.22, 0.027, x=0.5, y=0.0, yaw=0.0)
    _add_box(hm, 0.5, 0.085, 0.22, 0.012, 0.015)
    assert grasp_proposals(hm, seg)[0].why == "minor axis"


def test_a_grasp_across_a_screwdrivers_thin_shaft_goes_low_enough_for_the_pads_to_reach_it():
    # Table 3, 20 objects, episode 0 at 36cf1b6: a flat screwdriver, its handle 3.3 cm high and
    # its shaft 1.2 cm, read as a dome; every grasp went in at 2.4 cm, and those across the shaft
    # (its middle boxed in) closed above it, on nothing, three times.
    from tamp_rearr.policy.heuristic_actions import FINGERTIP_BELOW_TCP, PAD_OVERLAP, Proposal, pads_reach

    hm, _ = box_scene(0.032, 0.09, 0.033, x=0.44, y=0.0, yaw=0.0)  # the handle, along x
    gx, gy = hm.grid.to_world(*np.indices(hm.grid.shape))
    shaft = (gx > 0.485) & (gx < 0.61) & (np.abs(gy) < 0.004)
    hm.height[shaft] = 0.012
    seg = describe(0, hm.height > 0.004, hm)
    on_shaft = pads_reach(hm, seg.mask, Proposal("GRASP", 0.56, 0.0, 0.024, 0.0, "end"))
    assert on_shaft.z <= 0.012 + FINGERTIP_BELOW_TCP - PAD_OVERLAP + 1e-6  # the pads overlap the shaft
    on_handle = Proposal("GRASP", 0.44, 0.0, 0.024, 0.0, "middle")
    assert pads_reach(hm, seg.mask, on_handle) == on_handle  # tall enough there: unchanged
    for p in grasp_proposals(hm, seg):  # every proposal's pads reach what lies between them
        assert p.z == pads_reach(hm, seg.mask, p).z


@pytest.mark.parametrize("handle_x, shaft", [(0.44, (0.485, 0.61)), (0.56, (0.39, 0.515))])
def test_a_boxed_in_screwdriver_is_offered_end_grasps_on_its_heavy_handle_before_its_shaft(handle_x, shaft):
    # Held by its shaft, a flat screwdriver pivoted 53 degrees in the jaw (its weight is in the
    # handle) and could not be set down where it was meant to go (Table 3, 10 objects, episode 2).
    hm, _ = box_scene(0.032, 0.09, 0.033, x=handle_x, y=0.0, yaw=0.0)  # the handle, along x
    gx, gy = hm.grid.to_world(*np.indices(hm.grid.shape))
    hm.height[(gx > shaft[0]) & (gx < shaft[1]) & (np.abs(gy) < 0.006)] = 0.012  # the shaft
    seg = describe(0, hm.height > 0.004, hm)
    middle = float(np.mean(gx[seg.mask]))
    _add_box(hm, middle, 0.06, 0.03, 0.05, 0.08)  # tall neighbours either side of its middle
    _add_box(hm, middle, -0.06, 0.03, 0.05, 0.08)
    ends = [p for p in grasp_proposals(hm, seg) if _is_end_grasp(p)]
    handle_side = np.sign(handle_x - middle)
    assert ends, "boxed in about its middle: end grasps are offered"
    assert np.sign(ends[0].x - middle) == handle_side  # the handle's side first
    assert any(np.sign(p.x - middle) == -handle_side for p in ends)  # the shaft's still offered, after


def _boxed_in(hm, x, y, height, inner=0.07, thickness=0.035, length=0.20):
    """Four standing boxes `height` tall walling (x, y) in, `inner` from it: beyond the open
    fingers' reach (6.5 cm), within the hand's (10.4 cm along the jaw's closing line)."""
    d = inner + thickness / 2
    _add_box(hm, x + d, y, thickness, length, height)
    _add_box(hm, x - d, y, thickness, length, height)
    _add_box(hm, x, y + d, length, thickness, height)
    _add_box(hm, x, y - d, length, thickness, height)


def test_a_low_object_among_taller_neighbours_is_grasped_higher_where_the_hand_then_clears_them():
    # Table 3, 10 objects, position graph, episode 1 at e3eeb47: a cup 6.6 cm tall beside a
    # pudding box standing 8.9 cm had every 3-cm-deep grasp refused, the hand against the box.
    from tamp_rearr.policy.heuristic_actions import GRASP_DEPTH, SHALLOW_GRASP_DEPTH, neighbour_in_the_way

    hm, seg = ring_scene(0.070, 0.066)
    _boxed_in(hm, 0.5, 0.0, 0.089)
    props = grasp_proposals(hm, seg)
    first = props[0]
    assert "raised" in first.why and not neighbour_in_the_way(hm, seg.mask, first)
    assert 0.066 - GRASP_DEPTH < first.z <= 0.066 - SHALLOW_GRASP_DEPTH + 1e-6
    # At the usual depth every grasp is in the way, and those are still offered, last.
    usual = [p for p in props if "raised" not in p.why]
    assert usual and all(neighbour_in_the_way(hm, seg.mask, p) for p in usual)
    assert props[-len(usual):] == usual


@pytest.mark.parametrize("case", ["neighbours too tall", "object too tall"])
def test_no_grasp_is_raised_where_raising_does_not_clear_or_the_object_would_pivot(case):
    if case == "neighbours too tall":  # raised as far as it may go, the hand still meets them
        hm, seg = ring_scene(0.070, 0.066)
        _boxed_in(hm, 0.5, 0.0, 0.15)
    else:  # a standing bottle held by its top pivots in the jaw: never raised
        hm, seg = box_scene(0.05, 0.07, 0.17, yaw=0.0)
        _boxed_in(hm, 0.5, 0.0, 0.21)
    props = grasp_proposals(hm, seg)
    assert props and not any("raised" in p.why for p in props)
