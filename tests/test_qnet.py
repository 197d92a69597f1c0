"""Push/grasp Q-maps: shapes, the 16-rotation round trip, masking, and that it can learn."""

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from tamp_rearr.perception.heightmap import HeightmapGrid
from tamp_rearr.policy.nets import coarse_grid
from tamp_rearr.policy.qnet import NUM_ROTATIONS, QNet, grasp_angles, pad_to_square, push_angles, rotate, select_action

GRID = coarse_grid(HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002))


def test_sixteen_push_and_sixteen_grasp_maps_on_the_heightmap_grid():
    net = QNet().eval()
    h, w = GRID.shape
    with torch.no_grad():
        push, grasp = net(torch.randn(1, 4, h, w))
    assert push.shape == grasp.shape == (1, NUM_ROTATIONS, h, w)
    assert torch.isfinite(push).all() and torch.isfinite(grasp).all()
    assert grasp_angles()[-1] < np.pi and push_angles()[-1] < 2 * np.pi


def test_a_map_rotated_in_and_out_lands_where_it_started():
    h, w = GRID.shape
    x = torch.zeros(1, 1, h, w)
    x[0, 0, 40, 30] = 1.0
    padded, (top, left) = pad_to_square(x)
    for a in push_angles():
        angle = torch.tensor([float(a)])
        out = rotate(rotate(padded, -angle), angle)[0, 0, top:top + h, left:left + w]
        row, col = np.unravel_index(int(out.argmax()), out.shape)
        assert abs(row - 40) <= 1 and abs(col - 30) <= 1, a


def test_a_quarter_turn_moves_a_point_from_plus_x_to_plus_y():
    x = torch.zeros(1, 1, 192, 192)
    x[0, 0, 96, 116] = 1.0  # 20 cells along +x (columns) of the centre
    out = rotate(x, torch.tensor([np.pi / 2]))[0, 0]
    row, col = np.unravel_index(int(out.argmax()), out.shape)
    assert abs(row - 116) <= 1 and abs(col - 96) <= 1


def test_grasps_are_restricted_to_the_chosen_object():
    h, w = GRID.shape
    rng = np.random.default_rng(0)
    push = rng.normal(size=(NUM_ROTATIONS, h, w)) - 10.0
    grasp = rng.normal(size=(NUM_ROTATIONS, h, w))
    grasp[3, 10, 10] = 50.0  # the best grasp anywhere is off the object
    mask = np.zeros((h, w), bool)
    mask[60:70, 40:50] = True
    choice = select_action(push, grasp, mask, np.full((h, w), 0.05), GRID)
    assert choice.kind == "GRASP" and mask[choice.row, choice.col]
    assert choice.theta == pytest.approx(grasp_angles()[choice.rotation])
    assert choice.z == pytest.approx(0.02)
    free = select_action(push, grasp, None, np.zeros((h, w)), GRID)
    assert (free.row, free.col, free.rotation) == (10, 10, 3)


def test_a_short_training_run_on_a_fixed_replay_lowers_the_huber_loss():
    torch.manual_seed(0)
    h, w = 48, 40
    net = QNet()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(1)
    replay = []
    for _ in range(6):
        hm = torch.randn(1, 4, h, w)
        r, row, col = int(rng.integers(16)), int(rng.integers(h)), int(rng.integers(w))
        replay.append((hm, ("GRASP", r), row, col, float(rng.integers(2))))

    def loss_on(batch):
        total = 0.0
        for hm, (prim, r), row, col, y in batch:
            push, grasp = net(hm, which=[(prim, r)])
            q = (grasp if prim == "GRASP" else push)[0, r, row, col]
            total = total + F.smooth_l1_loss(q, torch.tensor(y))
        return total / len(batch)

    first = loss_on(replay).item()
    for _ in range(40):
        loss = loss_on(replay)
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        assert loss_on(replay).item() < 0.5 * first


class _FixedMaps(torch.nn.Module):
    """Stands in for the network: the same push and grasp maps for any input."""

    def __init__(self, push, grasp):
        super().__init__()
        self.push, self.grasp = torch.from_numpy(push)[None], torch.from_numpy(grasp)[None]

    def forward(self, x):
        return self.push, self.grasp


def test_the_q_map_selector_grasps_the_sequenced_object_and_not_where_a_grasp_failed():
    from types import SimpleNamespace

    from tamp_rearr.perception.heightmap import Heightmap
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions

    fine = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    h, w = GRID.shape
    height = np.zeros((h, w), np.float32)
    height[60:70, 40:50] = 0.05  # the sequenced object
    height[10:20, 10:20] = 0.05  # another one, with the best grasp Q of all
    net_hm = Heightmap(GRID, np.zeros((h, w, 3), np.uint8), height, np.zeros((h, w), np.int32))
    fine_mask = np.zeros(fine.shape, bool)
    fine_mask[120:140, 80:100] = True
    grasp = np.zeros((NUM_ROTATIONS, h, w), np.float32)
    grasp[4, 15, 15] = 5.0
    grasp[7, 65, 45] = 2.0  # the best on the sequenced object
    grasp[2, 64, 44] = 1.5  # the next best: another rotation, well inside the object
    push = np.full((NUM_ROTATIONS, h, w), -1.0, np.float32)
    selector = QMapActions(_FixedMaps(push, grasp), GRID)
    seg = SimpleNamespace(mask=fine_mask)
    fine_hm = Heightmap(fine, np.zeros((*fine.shape, 3), np.uint8), np.where(fine_mask, 0.05, 0.0).astype(np.float32),
                        np.zeros(fine.shape, np.int32))
    history = ObjectHistory()
    action, why = selector.decide(fine_hm, net_hm, seg, history)
    assert action.kind == "GRASP" and (why["q"]["rotation"], *why["q"]["cell"]) == (7, 65, 45)
    history.failed_grasps.append((action.x, action.y, why["q"]["rotation"]))
    again, why = selector.decide(fine_hm, net_hm, seg, history)
    assert (why["q"]["rotation"], *why["q"]["cell"]) == (2, 64, 44), "the failed grasp is not repeated"
    pushed, why = selector.decide(fine_hm, net_hm, seg, history, force="PUSH")
    assert pushed.kind == "PUSH" and np.hypot(pushed.x - action.x, pushed.y - action.y) < 0.12


def test_the_q_map_selector_pushes_clear_of_objects_at_their_goal():
    from types import SimpleNamespace

    from tamp_rearr.perception.heightmap import Heightmap
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions

    fine = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    h, w = GRID.shape
    height = np.zeros((h, w), np.float32)
    height[60:70, 40:50] = 0.05  # the sequenced object
    height[60:70, 55:60] = 0.12  # a standing object at its goal, 2 cm beyond it along +x
    net_hm = Heightmap(GRID, np.zeros((h, w, 3), np.uint8), height, np.zeros((h, w), np.int32))
    fine_mask, fine_home = np.zeros(fine.shape, bool), np.zeros(fine.shape, bool)
    fine_mask[120:140, 80:100] = True
    fine_home[120:140, 110:120] = True
    fine_hm = Heightmap(fine, np.zeros((*fine.shape, 3), np.uint8), np.zeros(fine.shape, np.float32),
                        np.zeros(fine.shape, np.int32))
    push = np.full((NUM_ROTATIONS, h, w), -1.0, np.float32)
    push[0, 65, 37] = 2.0  # the best: along +x, into the object at its goal
    push[4, 57, 45] = 1.0  # along +y, clear of it
    selector = QMapActions(_FixedMaps(push, np.zeros_like(push)), GRID)
    seg = SimpleNamespace(mask=fine_mask)
    chosen = lambda protected: selector.decide(fine_hm, net_hm, seg, ObjectHistory(), force="PUSH",
                                               protected=protected)[1]["q"]
    assert (chosen(None)["rotation"], *chosen(None)["cell"]) == (0, 65, 37)
    assert (chosen(fine_home)["rotation"], *chosen(fine_home)["cell"]) == (4, 57, 45)


def test_the_q_map_selector_grasps_a_round_fruit_above_its_middle_as_the_heuristic_does():
    # Pinched at its widest part, an apple turns over in the jaw; the Q-maps' grasp height (3 cm
    # below the local top) would put the pads there on a 7 cm fruit.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.perception.heightmap import Heightmap
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions
    from tamp_rearr.policy.heuristic_actions import FINGERTIP_BELOW_TCP
    from tamp_rearr.policy.nets import downsample_mask

    fine = HeightmapGrid.for_world(WorldConfig())
    gx, gy = fine.to_world(*np.indices(fine.shape))
    r2 = ((gx - 0.5) ** 2 + gy ** 2) / 0.0375 ** 2
    mask = r2 <= 1.0
    height = np.where(mask, 0.035 + 0.035 * np.sqrt(np.clip(1.0 - r2, 0.0, 1.0)), 0.0).astype(np.float32)
    fine_hm = Heightmap(fine, np.zeros((*fine.shape, 3), np.uint8), height, np.zeros(fine.shape, np.int32))
    coarse = downsample_mask(mask, 2, GRID.shape)
    h, w = GRID.shape
    coarse_height = np.where(coarse, 0.07, 0.0).astype(np.float32)
    net_hm = Heightmap(GRID, np.zeros((h, w, 3), np.uint8), coarse_height, np.zeros((h, w), np.int32))
    grasp = np.zeros((NUM_ROTATIONS, h, w), np.float32)
    grasp[0, GRID.to_cell(0.5, 0.0)[0], GRID.to_cell(0.5, 0.0)[1]] = 3.0  # at the fruit's centre
    selector = QMapActions(_FixedMaps(np.full_like(grasp, -1.0), grasp), GRID)
    action, _ = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=mask), ObjectHistory())
    assert action.kind == "GRASP"
    assert action.z - FINGERTIP_BELOW_TCP > 0.035 + 0.004  # the pads' lower edge above the middle
    assert action.z < 0.07 - 0.005


def test_the_q_map_selector_passes_over_a_grasp_whose_jaw_would_close_on_a_neighbour_too():
    # The heuristic's rule (16-20 selective episode 7 at db84833: a grasp across one screwdriver
    # lifted the other, lying beside it in the open jaw), for the Q-maps: the best grasp closes
    # across the tool's middle and would catch the shaft lying along it there; the next, across
    # the tool beyond the shaft's end, does not.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.perception.heightmap import Heightmap
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions
    from tamp_rearr.policy.nets import downsample_mask

    fine = HeightmapGrid.for_world(WorldConfig())
    gx, gy = fine.to_world(*np.indices(fine.shape))
    tool = (np.abs(gx - 0.5) <= 0.10) & (np.abs(gy) <= 0.015)
    shaft = (np.abs(gx - 0.48) <= 0.05) & (np.abs(gy - 0.027) <= 0.006)
    h, w = GRID.shape
    across = 0  # jaw closing along y, across the tool
    grasp = np.zeros((NUM_ROTATIONS, h, w), np.float32)
    middle, beyond = GRID.to_cell(0.5, 0.0), GRID.to_cell(0.57, 0.0)
    grasp[(across, *middle)], grasp[(across, *beyond)] = 3.0, 2.0

    def chosen(neighbour):
        height = np.where(tool, 0.027, np.where(shaft & neighbour, 0.015, 0.0)).astype(np.float32)
        fine_hm = Heightmap(fine, np.zeros((*fine.shape, 3), np.uint8), height, np.zeros(fine.shape, np.int32))
        coarse = downsample_mask(height > 0.0, 2, GRID.shape)
        net_hm = Heightmap(GRID, np.zeros((h, w, 3), np.uint8), np.where(coarse, 0.027, 0.0).astype(np.float32),
                           np.zeros((h, w), np.int32))
        selector = QMapActions(_FixedMaps(np.full_like(grasp, -1.0), grasp), GRID)
        action, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=tool), ObjectHistory())
        return action.kind, why["q"]["rotation"], tuple(why["q"]["cell"])

    assert chosen(False) == ("GRASP", across, tuple(middle))
    assert chosen(True) == ("GRASP", across, tuple(beyond))


def _flat_topped(*objects):
    """Heightmaps (fine, and the network's grid) of `objects`, (mask, top) pairs on the fine
    grid of the default world, each standing `top` m tall (an earlier one where two overlap),
    nothing else on the table."""
    from tamp_rearr.config import WorldConfig
    from tamp_rearr.perception.heightmap import Heightmap
    from tamp_rearr.policy.nets import downsample_mask

    fine = HeightmapGrid.for_world(WorldConfig())
    h, w = GRID.shape
    height, coarse = np.zeros(fine.shape, np.float32), np.zeros((h, w), np.float32)
    for mask, top in reversed(objects):
        height = np.where(mask, top, height).astype(np.float32)
        coarse = np.where(downsample_mask(mask, 2, GRID.shape), top, coarse).astype(np.float32)
    fine_hm = Heightmap(fine, np.zeros((*fine.shape, 3), np.uint8), height, np.zeros(fine.shape, np.int32))
    net_hm = Heightmap(GRID, np.zeros((h, w, 3), np.uint8), coarse, np.zeros((h, w), np.int32))
    return fine_hm, net_hm


@pytest.mark.parametrize("length", [0.10, 0.088], ids=["10 cm box", "8.8 cm box, 2 mm under each finger"])
def test_the_q_map_selector_passes_over_a_grasp_whose_fingers_would_land_on_the_objects_top(length):
    # Full-arm benchmark, 10 objects, episode 0 with the shipped weights (534ed6c): 14 of 21
    # grasps went down with the jaw across a box's long side, wider than the open jaw, and
    # stopped with the fingertips on its top. The heuristic never proposes such a grasp
    # (`fingers_land_on`); the Q-maps' best one gives way to the next best that straddles it.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions

    fine = HeightmapGrid.for_world(WorldConfig())
    gx, gy = fine.to_world(*np.indices(fine.shape))
    box = (np.abs(gx - 0.5) <= length / 2) & (np.abs(gy) <= 0.025)  # along x, 5 cm along y, 6 cm tall
    fine_hm, net_hm = _flat_topped((box, 0.06))
    h, w = GRID.shape
    across, along = 0, NUM_ROTATIONS // 2  # jaw closing along y (over the 5 cm side), along x (the long side)
    r, c = GRID.to_cell(0.5, 0.0)

    def chosen(q_along, q_across):
        grasp = np.zeros((NUM_ROTATIONS, h, w), np.float32)
        grasp[along, r, c], grasp[across, r, c] = q_along, q_across
        selector = QMapActions(_FixedMaps(np.full_like(grasp, -1.0), grasp), GRID)
        action, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=box), ObjectHistory())
        return action.kind, why["q"]["rotation"]

    assert chosen(2.0, 3.0) == ("GRASP", across)
    assert chosen(3.0, 2.0) == ("GRASP", across), "the grasp across the long side lands on the box"


def test_the_q_map_selector_passes_over_a_grasp_whose_pads_would_close_on_the_objects_edge():
    # Full-arm Q-map cells (10 objects, scenes rebuilt from the step logs): no grasp held whose
    # object reached less than 5 mm past the pads' middle line to one side; they slip off the
    # edge. A 10 x 5 cm box along x, the jaw closing along y: the best grasp's cell sits 2 mm
    # inside the box's end (on its mask), the next best is at its middle.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions
    from tamp_rearr.policy.heuristic_actions import Proposal, pads_straddle

    fine = HeightmapGrid.for_world(WorldConfig())
    gx, gy = fine.to_world(*np.indices(fine.shape))
    box = (np.abs(gx - 0.5) <= 0.05) & (np.abs(gy) <= 0.025)
    fine_hm, net_hm = _flat_topped((box, 0.04))
    h, w = GRID.shape
    centre = GRID.to_cell(0.5, 0.0)
    end = GRID.to_cell(0.548, 0.0)
    end_x = float(GRID.to_world(*end)[0])
    assert 0.545 <= end_x < 0.55  # on the box, the pads' middle line less than 5 mm from its end
    grasp = np.zeros((NUM_ROTATIONS, h, w), np.float32)
    grasp[0][end], grasp[0][centre] = 3.0, 2.0  # rotation 0: the jaw closes along y
    selector = QMapActions(_FixedMaps(np.full_like(grasp, -1.0), grasp), GRID)
    action, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=box), ObjectHistory())
    assert action.kind == "GRASP" and tuple(why["q"]["cell"]) == tuple(int(v) for v in centre)
    # The rule itself: the pads' middle line 2 mm from the end fails it, 8 mm in passes it.
    at = lambda x: Proposal("GRASP", x, 0.0, 0.03, 0.0, "test")
    assert not pads_straddle(fine_hm, box, at(0.548))
    assert pads_straddle(fine_hm, box, at(0.542)) and pads_straddle(fine_hm, box, at(0.5))
    assert not pads_straddle(fine_hm, box, at(0.56)), "beyond the end: nothing between the pads"


def test_a_q_map_grasp_whose_finger_would_meet_a_neighbour_goes_last():
    # Full-arm Q-map cells (10 objects, scenes rebuilt): the planner refused 32 Q-map grasps,
    # every one with a finger or the hand against a neighbour by the heuristic's check
    # (`_grasp_meets`), which also flagged 15 executed grasps, 7 of them held (67 of the other
    # 84 held). A box 10 x 5 cm along x, the jaw closing along y; a 3 cm post stands where the
    # +y finger of a grasp at its middle comes down.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.policy.action_selection import MAX_PUSHES_BEFORE_GRASP, ObjectHistory, QMapActions

    fine = HeightmapGrid.for_world(WorldConfig())
    gx, gy = fine.to_world(*np.indices(fine.shape))
    box = (np.abs(gx - 0.5) <= 0.05) & (np.abs(gy) <= 0.025)
    post = (np.abs(gx - 0.5) <= 0.01) & (gy >= 0.047) & (gy <= 0.065)
    fine_hm, net_hm = _flat_topped((box, 0.04), (post, 0.03))
    h, w = GRID.shape
    middle, aside = GRID.to_cell(0.5, 0.0), GRID.to_cell(0.53, 0.0)  # aside: the fingers 2 cm clear of the post

    def decide(cells, **kwargs):  # grasps at `cells` only, pushes everywhere at Q -1
        grasp = np.full((NUM_ROTATIONS, h, w), -np.inf, np.float32)
        for cell, q in cells:
            grasp[0][cell] = q
        selector = QMapActions(_FixedMaps(np.full_like(grasp, -1.0), grasp), GRID)
        history = ObjectHistory()
        history.pushes_since_grasp = kwargs.pop("pushes", 0)
        action, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=box), history, **kwargs)
        return action.kind, tuple(why["q"]["cell"]) if action.kind == "GRASP" else None

    cell = lambda rc: tuple(int(v) for v in rc)
    assert decide([(middle, 3.0), (aside, 2.0)]) == ("GRASP", cell(aside))
    # With no other grasp: any clear push first (Q -1 here), the held-back grasp when pushes are
    # not wanted, and after two pushes a clear grasp only, so another push makes room.
    assert decide([(middle, 3.0)])[0] == "PUSH"
    assert decide([(middle, 3.0)], force="GRASP") == ("GRASP", cell(middle))
    assert decide([(middle, 3.0)], pushes=MAX_PUSHES_BEFORE_GRASP)[0] == "PUSH"
    assert decide([(middle, 3.0), (aside, 2.0)], pushes=MAX_PUSHES_BEFORE_GRASP) == ("GRASP", cell(aside))


def test_no_q_map_grasp_puts_an_open_finger_off_the_heightmap():
    # Full-arm benchmark, 10 objects, shipped weights (97d439e): of 20 executed grasps with one
    # open finger beyond the heightmap's edge, 15 landed on what the map could not show or
    # closed on nothing. A cylinder lying 2 cm inside the -y edge, along x: its best Q-map grasp
    # closes along y, a finger past the edge; the next, closing along x, stays on the map.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions

    fine = HeightmapGrid.for_world(WorldConfig())
    gx, gy = fine.to_world(*np.indices(fine.shape))
    edge_y = fine.y_range[0]
    can = (np.abs(gx - 0.5) <= 0.033) & (np.abs(gy - (edge_y + 0.02)) <= 0.018)  # 6.6 x 3.6 cm
    fine_hm, net_hm = _flat_topped((can, 0.036))
    h, w = GRID.shape
    across_edge, along_edge = 0, NUM_ROTATIONS // 2  # the jaw closing along y, along x
    r, c = GRID.to_cell(0.5, edge_y + 0.02)
    grasp = np.zeros((NUM_ROTATIONS, h, w), np.float32)
    grasp[across_edge, r, c], grasp[along_edge, r, c] = 3.0, 2.0
    selector = QMapActions(_FixedMaps(np.full_like(grasp, -1.0), grasp), GRID)
    action, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=can), ObjectHistory())
    assert (action.kind, why["q"]["rotation"]) == ("GRASP", along_edge)
    # In the middle of the table, the best grasp at either rotation is taken as it is.
    from tamp_rearr.policy.qnet import grasps_with_fingers_on_map
    on = grasps_with_fingers_on_map((h, w), GRID.resolution, 0.052)
    assert on[:, h // 2, w // 2].all()
    assert not on[across_edge, r, c] and on[along_edge, r, c]


def test_no_push_carries_an_object_out_of_the_workspace():
    from tamp_rearr.policy.qnet import pushes_kept_inside

    h, w = GRID.shape
    inside = pushes_kept_inside((h, w), GRID.resolution, 0.15, 0.0)
    east = int(np.argmin(np.abs(push_angles() - 0.0)))  # along +x: the columns
    north = int(np.argmin(np.abs(push_angles() - np.pi / 2)))  # along +y: the rows
    assert inside[east, h // 2, 5] and not inside[east, h // 2, w - 5]
    assert inside[north, 5, w // 2] and not inside[north, h - 5, w // 2]
    assert inside[:, h // 2, w // 2].all()  # from the centre every direction is fine


def test_no_q_map_push_carries_its_object_into_a_standing_neighbour_beside_the_fingers_lane():
    # A mug pushed 10 cm along -y carried a standing mustard bottle and a banana ahead of it out
    # of the workspace (Q-map cell, 10 objects, episode 0, step 21 at 2950081): the bottle lay
    # beside the fingers' lane, in the mug's.
    from types import SimpleNamespace

    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions

    fine = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    gx, gy = fine.to_world(*np.indices(fine.shape))
    box = (np.abs(gx - 0.45) <= 0.035) & (np.abs(gy) <= 0.03)  # 7 cm across
    bottle = np.hypot(gx - 0.495, gy + 0.13) <= 0.018  # 17 cm tall, 13 cm along -y, 4.5 cm aside
    fine_hm, net_hm = _flat_topped((box, 0.05), (bottle, 0.17))
    h, w = GRID.shape
    south, north = (int(np.argmin(np.abs(push_angles() - a))) for a in (1.5 * np.pi, 0.5 * np.pi))
    push = np.full((NUM_ROTATIONS, h, w), -1.0, np.float32)
    push[(south, *GRID.to_cell(0.45, 0.06))] = 2.0  # along -y: the box into the bottle
    push[(north, *GRID.to_cell(0.45, -0.06))] = 1.0  # along +y: into free table
    selector = QMapActions(_FixedMaps(push, np.zeros_like(push)), GRID)
    action, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=box), ObjectHistory(), force="PUSH")
    assert why["q"]["rotation"] == north, why


def test_an_object_is_rated_by_the_best_q_of_a_grasp_on_it_or_a_push_beside_it():
    # The no-sequencing baseline (graphs/sequencing.rank_by_action_value) takes next the object
    # the Q-maps rate highest; a Q on bare table, or a push too far off to move the object,
    # must not lift an object's rating.
    from types import SimpleNamespace

    from tamp_rearr.policy.action_selection import QMapActions

    fine = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    gx, gy = fine.to_world(*np.indices(fine.shape))
    a = (np.abs(gx - 0.40) <= 0.02) & (np.abs(gy + 0.15) <= 0.02)
    b = (np.abs(gx - 0.55) <= 0.02) & (np.abs(gy - 0.15) <= 0.02)
    fine_hm, net_hm = _flat_topped((a, 0.05), (b, 0.05))
    h, w = GRID.shape
    push = np.full((NUM_ROTATIONS, h, w), -1.0, np.float32)
    grasp = np.full_like(push, -1.0)
    grasp[(3, *GRID.to_cell(0.40, -0.15))] = 0.6  # a grasp of a
    grasp[(5, *GRID.to_cell(0.47, 0.0))] = 9.0  # a "grasp" of the bare table between them
    push[(0, *GRID.to_cell(0.55, 0.10))] = 0.8  # a push from 3 cm beside b
    push[(1, *GRID.to_cell(0.40, 0.0))] = 7.0  # 13 cm from a's edge, 15 cm from b's
    selector = QMapActions(_FixedMaps(push, grasp), GRID)

    def value(mask):
        return selector.object_value(fine_hm, net_hm, SimpleNamespace(mask=mask))

    assert value(a) == pytest.approx(0.6)
    assert value(b) == pytest.approx(0.8)
    assert value(np.zeros_like(a)) == -np.inf  # nothing seen of it: rated below every object


def _two_push_scene(neighbour: bool = False, plate: bool = False):
    """A 4 cm box at (0.45, 0); its best Q-map push along +x from 5 cm behind it, the next along
    -y from 4 cm beside it; with `neighbour`, an 8 cm tall block 10 cm to the side of the +x
    stroke, under the hand's length (which lies across the stroke) but clear of the -y push;
    with `plate`, a 2 cm plate 1.2 cm beside the +x push's start: clear of the start cell, under
    the closed jaw lying across the push, and too low for the hand's body to meet."""
    from types import SimpleNamespace

    from tamp_rearr.policy.action_selection import QMapActions

    fine = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    gx, gy = fine.to_world(*np.indices(fine.shape))
    box = (np.abs(gx - 0.45) <= 0.02) & (np.abs(gy) <= 0.02)
    block = (np.abs(gx - 0.45) <= 0.015) & (np.abs(gy - 0.10) <= 0.015) & neighbour
    plate_cells = (np.abs(gx - 0.40) <= 0.015) & (gy >= 0.012) & (gy <= 0.03) & plate
    fine_hm, net_hm = _flat_topped((box, 0.05), (block, 0.08), (plate_cells, 0.02))
    h, w = GRID.shape
    east, south = 0, int(np.argmin(np.abs(push_angles() - 1.5 * np.pi)))
    push = np.full((NUM_ROTATIONS, h, w), -1.0, np.float32)
    push[(east, *GRID.to_cell(0.40, 0.0))] = 2.0
    push[(south, *GRID.to_cell(0.45, 0.04))] = 1.0
    selector = QMapActions(_FixedMaps(push, np.zeros_like(push)), GRID)
    return selector, fine_hm, net_hm, SimpleNamespace(mask=box), (east, south)


def test_the_q_map_selector_does_not_offer_again_a_push_that_could_not_be_planned():
    # Offered again at once, a refused push ended the agent's decision, and the next look at the
    # unchanged scene offered it once more.
    from tamp_rearr.policy.action_selection import ObjectHistory

    selector, fine_hm, net_hm, seg, (east, south) = _two_push_scene(neighbour=False)
    history = ObjectHistory()
    first, why = selector.decide(fine_hm, net_hm, seg, history, force="PUSH")
    assert why["q"]["rotation"] == east
    history.failed_pushes.append((first.x, first.y, first.theta))
    second, why = selector.decide(fine_hm, net_hm, seg, history, force="PUSH")
    assert why["q"]["rotation"] == south and np.hypot(second.x - 0.45, second.y - 0.04) < 0.005


def test_the_q_map_selector_passes_over_a_push_whose_hand_would_sweep_a_neighbour():
    from tamp_rearr.policy.action_selection import ObjectHistory

    for neighbour, expected in ((False, 0), (True, 1)):
        selector, fine_hm, net_hm, seg, rotations = _two_push_scene(neighbour)
        _, why = selector.decide(fine_hm, net_hm, seg, ObjectHistory(), force="PUSH")
        assert why["q"]["rotation"] == rotations[expected], neighbour


def test_after_two_pushes_of_an_object_the_q_map_selector_grasps_it_though_a_push_rates_higher():
    # Training pays 0.5 for any push that changes the depth, so a push keeps out-rating a grasp
    # the net gives under even odds: in the full-arm benchmark at 2950081, 25 objects were left
    # on the table and 20 had ended with six pushes and no grasp.
    from tamp_rearr.policy.action_selection import MAX_PUSHES_BEFORE_GRASP, ObjectHistory, QMapActions

    pushes_only, fine_hm, net_hm, seg, (east, _) = _two_push_scene(neighbour=False)
    push = pushes_only.net.push[0].numpy()
    grasp = np.full_like(push, -np.inf)
    grasp[(0, *GRID.to_cell(0.45, 0.0))] = 1.0  # the box's one grasp, under the best push's 2.0
    selector = QMapActions(_FixedMaps(push, grasp), GRID)
    history = ObjectHistory()
    for pushes in range(MAX_PUSHES_BEFORE_GRASP):
        history.pushes_since_grasp = pushes
        action, why = selector.decide(fine_hm, net_hm, seg, history)
        assert (action.kind, why["q"]["rotation"]) == ("PUSH", east), pushes
    history.pushes_since_grasp = MAX_PUSHES_BEFORE_GRASP
    action, why = selector.decide(fine_hm, net_hm, seg, history)
    assert action.kind == "GRASP" and np.hypot(action.x - 0.45, action.y) < 0.005
    assert why["q"]["best_push"] == pytest.approx(2.0) and "a grasp after 2 pushes" in why["proposal"]
    # A push asked for is still a push, and with no grasp left on the object the push comes back.
    assert selector.decide(fine_hm, net_hm, seg, history, force="PUSH")[0].kind == "PUSH"
    history.failed_grasps.append((action.x, action.y, None))
    assert selector.decide(fine_hm, net_hm, seg, history)[0].kind == "PUSH"


def test_the_q_map_selector_finds_a_clear_push_behind_many_its_image_check_turns_down(monkeypatch):
    # At 32 turned down, the untrained network's selector fell back to a push whose hand its
    # own check said would sweep a neighbour; the planner refused that and 37 more, and the
    # failed plans used up the step budget (full-arm cell at 735e9c7, 10 objects, episode 1).
    from scipy.ndimage import label

    from tamp_rearr.policy import action_selection
    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions
    from tamp_rearr.policy.heuristic_actions import MIN_NEIGHBOUR_HEIGHT, Proposal, _others, _push_hand_sweeps

    selector, fine_hm, net_hm, seg, (east, south) = _two_push_scene(neighbour=True)
    push = selector.net.push[0].numpy().copy()
    others = _others(fine_hm, seg.mask)
    blobs, _ = label(others & (fine_hm.height > MIN_NEIGHBOUR_HEIGHT))
    # Pushes 2.4 cm apart around the box (each turned down on its own), along +x, +y and -x,
    # the best Q of all wherever the hand would sweep the 8 cm block; the clear push along -y
    # (Q 1.0) comes after them.
    swept = 0
    for r in (0, 4, 8):
        for x in np.arange(0.37, 0.531, 0.024):
            for y in np.arange(-0.08, 0.081, 0.024):
                if _push_hand_sweeps(fine_hm, others, blobs, Proposal("PUSH", x, y, 0.0, push_angles()[r], ""), (),
                                     selector.stroke):
                    push[(r, *GRID.to_cell(x, y))] = 2.0
                    swept += 1
    assert 32 < swept < action_selection.MAX_REJECTIONS
    selector = QMapActions(_FixedMaps(push, np.full_like(push, -np.inf)), GRID, selector.stroke)
    picked = lambda: selector.decide(fine_hm, net_hm, seg, ObjectHistory(), force="PUSH")[1]["q"]  # noqa: E731
    assert picked()["rotation"] == south
    monkeypatch.setattr(action_selection, "MAX_REJECTIONS", 32)
    assert picked()["rotation"] != south, "turned down 32 times, the selector falls back to a push that sweeps"


def test_the_q_map_selector_passes_over_a_push_whose_closed_fingers_would_come_down_on_a_neighbour():
    # The planner refuses such a push ("the push would start on top of an object"): 35 of the
    # Q-map cell's refused pushes at 2950081 and 73 of the untrained network's at 735e9c7.
    from tamp_rearr.policy.action_selection import ObjectHistory

    selector, fine_hm, net_hm, seg, (east, south) = _two_push_scene(plate=True)
    _, why = selector.decide(fine_hm, net_hm, seg, ObjectHistory(), force="PUSH")
    assert why["q"]["rotation"] == south, why


def test_a_q_map_push_whose_hand_would_pass_over_the_object_itself_is_turned_down():
    # A push starting beside a tall sequenced mug and moving away from it: the planner keeps the
    # mug in the hand's check (it is not on the stroke's line) and refused it, in turn with the
    # pushes like it (full-arm cell at e94a003, untrained network, 10 objects, episode 0).
    from types import SimpleNamespace

    from tamp_rearr.policy.action_selection import ObjectHistory, QMapActions

    fine = HeightmapGrid((0.25, 0.70), (-0.30, 0.30), 0.002)
    gx, gy = fine.to_world(*np.indices(fine.shape))
    box = (np.abs(gx - 0.55) <= 0.02) & (np.abs(gy) <= 0.02)  # 8 cm tall, over the hand's underside
    fine_hm, net_hm = _flat_topped((box, 0.08))
    h, w = GRID.shape
    east, west = 0, NUM_ROTATIONS // 2
    push = np.full((NUM_ROTATIONS, h, w), -1.0, np.float32)
    push[(west, *GRID.to_cell(0.505, 0.0))] = 2.0  # away from the box, the hand over its near side
    push[(east, *GRID.to_cell(0.505, 0.0))] = 1.0  # into it: the box is what the fingers push
    selector = QMapActions(_FixedMaps(push, np.zeros_like(push)), GRID)
    _, why = selector.decide(fine_hm, net_hm, SimpleNamespace(mask=box), ObjectHistory(), force="PUSH")
    assert why["q"]["rotation"] == east, why
