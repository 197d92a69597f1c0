"""Which action on the sequenced object: GRASP or PUSH, where, at which rotation.

Two selectors with one interface (`perception.actions` in a scenario):

- `QMapActions` (the paper's way): the learned push and grasp Q-maps (policy/qnet.py) of the
  current 4 mm heightmap, the GRASP maps masked to the sequenced object, the PUSH maps to free
  cells within reach of it (a push elsewhere would not serve the object sequencing chose),
  highest Q over both; no push whose stroke would carry an object out of the workspace.
  Grasps that already failed on this object, and pushes that could not be planned in the
  scene as it is, are masked out around their cell (2 cm) and rotation (+-1), so a repeated
  observation does not repeat a failed action. No grasp has an open finger off the heightmap
  (`qnet.grasps_with_fingers_on_map`). A grasp whose open fingers would come down on
  the object's own top (`heuristic_actions.fingers_land_on`, from the fingers' inner faces:
  the fingertips land on it and the descent stops), whose pads would close on a neighbour
  too (`closes_on_another`) or on the object's edge alone (`pads_straddle`), or a push whose
  hand, above the fingers, would sweep a neighbour or whose closed fingers would come down on
  one at its start (the motion planner refuses those), gives way to the next best, up to
  `MAX_REJECTIONS` of them. After `MAX_PUSHES_BEFORE_GRASP` pushes of the object since a grasp
  of it last went down, the next decision takes the best grasp (the best push only if no
  grasp is left). A grasp whose fingers or hand would meet a neighbour
  (`heuristic_actions._grasp_meets`, the heuristic's ranking check) is taken only when no
  other action passes.
- `HeuristicActions`: the image-geometry baseline (policy/heuristic_actions.py): grasp
  proposals in turn (all of them while they fail to plan), a push after `MAX_GRASP_FAILURES`
  grasps that closed on nothing or once every proposal has failed.

`decide` returns a `Proposal` and a dict for the step record (the Q-map choice carries its
maps, for the overlays). `object_value` rates an object by the selector's best action on it,
for the no-sequencing baseline (graphs/sequencing.py, "unsequenced"): the highest GRASP Q in
its mask or PUSH Q beside it for the Q-maps; for the heuristic, 1 where its first grasp is
clear of neighbours, 0.5 where every grasp would meet one, 0 with no grasp at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tamp_rearr.config import TOPPLE_HEIGHT, MotionConfig
from tamp_rearr.policy.heuristic_actions import (FINGER_TO, OPEN_FINGER_INNER, Proposal, PushStroke, _others,
                                                 closes_on_another, fingers_land_on, grasp_proposals, neighbour_in_the_way,
                                                 pads_straddle, push_proposals, q_grasp_z)
from tamp_rearr.policy.nets import downsample_mask, heightmap_channels

FINGER_MIDDLE = (OPEN_FINGER_INNER + FINGER_TO) / 2  # m from the TCP to an open finger's middle
MAX_GRASP_FAILURES = 3  # heuristic: failed grasps on one object before it is pushed instead
PUSH_NEAR_OBJECT = 0.08  # m: a Q-map push starts this close to the sequenced object at most
FAILED_RADIUS = 0.02  # m around a failed grasp that the Q-map selector leaves alone
# A Q-map push must end this far inside the workspace after its 10 cm stroke (the object it
# moves is ahead of the fingers): in the first benchmark 15 % of the objects left the
# workspace by pushes, which training rewarded as successful pushes (the depth changed).
PUSH_EDGE_MARGIN = 0.05
# Q-map actions turned down in one decision (grasps whose pads would close on a neighbour too,
# pushes whose hand would sweep one or whose closed fingers would come down on one; each takes
# out its cell's 2 cm and its rotation) before the selector falls back to the best push left.
# In the hand-against-arm benchmark, 12 of 15 Q-map pushes were refused by the planner for the
# hand's sweep, and a refused Q-map push was offered again at once, which ended the decision.
# At 32, the untrained network's first decision in the full-arm cell at 735e9c7 (10 objects,
# episode 1) ran out of them and fell back to a push the image check had turned down; the
# planner refused it and 37 more of that kind, and the failed plans used up the episode's step
# budget with 12 actions done. At 128, the same image gave a clear push after 39 checks.
MAX_REJECTIONS = 128
# Q-map pushes executed on one object since a grasp of it last went down, after which its next
# decision offers grasps only (pushes again if every grasp is masked or turned down). Training
# rewards any push that changes the depth (0.5), so a push keeps a Q above a grasp the net
# rates below even odds: in the full-arm benchmark at 2950081 (19 episodes, 10 objects), 25
# objects were left on the table and 20 ended with six pushes and no grasp, while grasps that
# followed one or two pushes held 17 of 19 times.
MAX_PUSHES_BEFORE_GRASP = 2


@dataclass
class ObjectHistory:
    """What was tried on one object (by the agent's object key)."""

    grasp_failures: int = 0  # grasps that went down and came back empty
    plan_failures: int = 0  # grasps that could not be planned (nothing moved)
    pushes: int = 0  # pushes executed
    pushes_since_grasp: int = 0  # pushes executed since a grasp of it last went down
    failed_grasps: list = field(default_factory=list)  # (x, y, rotation index or None)
    # Pushes (x, y, theta) that could not be planned in the scene as it is (an unreachable
    # start, the hand against a tall neighbour): not offered again until the scene changes.
    failed_pushes: list = field(default_factory=list)
    last_xy: tuple | None = None  # where the object was seen at the agent's last decision (world x, y)
    # Where the objects are that the last refused grasps of it would have met, (x, y) of each
    # one's outline centre as the motion layer names them (MotionOutcome.in_the_way).
    in_the_way: list = field(default_factory=list)


class HeuristicActions:
    name = "heuristic"

    def __init__(self, fixtures=(), stroke: PushStroke = PushStroke()):
        self.fixtures = tuple(fixtures)  # WorldConfig.fixtures_from_above: the bin's walls
        self.stroke = stroke  # the PUSH primitive's length and height (MotionConfig)

    def decide(self, hm, net_hm, seg, history: ObjectHistory, force: str | None = None, protected=None):
        """`force`: "GRASP" or "PUSH" to consider that primitive only (None: the selector's choice).
        `protected`: cells (of `hm`) of the objects at their goal, which pushes keep out of."""
        proposals = [] if force == "PUSH" or (history.grasp_failures >= MAX_GRASP_FAILURES and force != "GRASP") \
            else grasp_proposals(hm, seg, self.fixtures)
        # Each failed grasp moves on to the next proposal; one that could not even be planned
        # costs nothing, so the whole list is tried before a push, but three that went down
        # and closed on nothing call for a push.
        tried = history.grasp_failures + history.plan_failures
        if proposals and (tried < len(proposals) or force == "GRASP"):
            p = proposals[tried % len(proposals)]
            return p, {"selector": self.name, "proposal": p.why}
        pushes = push_proposals(hm, seg, fixtures=self.fixtures, stroke=self.stroke, protected=protected) \
            if force != "GRASP" else []
        pushes = [p for p in pushes if (p.x, p.y, p.theta) not in history.failed_pushes]
        if not pushes:
            return None, {"selector": self.name, "proposal": "nothing to push"}
        p = pushes[history.pushes % min(3, len(pushes))]
        return p, {"selector": self.name, "proposal": p.why}

    def object_value(self, hm, net_hm, seg) -> float:
        proposals = grasp_proposals(hm, seg, self.fixtures)
        if not proposals:
            return 0.0
        return 0.5 if neighbour_in_the_way(hm, seg.mask, proposals[0], self.fixtures) else 1.0


class QMapActions:
    name = "qnet"

    def __init__(self, net, net_grid, stroke: PushStroke = PushStroke(), fixtures=()):
        self.net = net
        self.net_grid = net_grid
        self.stroke = stroke  # the PUSH primitive's length: pushes that would leave the view are masked
        self.fixtures = tuple(fixtures)  # WorldConfig.fixtures_from_above: what a push's hand must clear
        self._cache = None  # (id of the heightmap, maps): the occupant redirect reuses them
        # Fixed per grid: the world (x, y) of every cell, and the pushes whose stroke stays inside.
        self._cell_xy = net_grid.to_world(*np.indices(net_grid.shape))
        self._pushes_inside = None
        self._fingers_on_map = None  # (16, H, W): grasps whose open fingers both lie on the map

    def maps(self, net_hm):
        from tamp_rearr.policy.qnet import q_maps

        if self._cache is None or self._cache[0] is not net_hm:
            self._cache = (net_hm, q_maps(self.net, heightmap_channels(net_hm.color, net_hm.height)))
        return self._cache[1]

    def _object_cells(self, hm, net_hm, seg):
        """The object's cells on the net's grid, the cells a push may start from to serve it
        (free, within PUSH_NEAR_OBJECT of it) and the occupied cells."""
        from scipy.ndimage import binary_dilation

        from tamp_rearr.policy.qnet import action_masks

        res = self.net_grid.resolution
        mask = downsample_mask(seg.mask, round(res / hm.grid.resolution), self.net_grid.shape)
        push_ok, occupied = action_masks(net_hm.height, res)
        push_ok &= binary_dilation(mask, iterations=max(1, int(round(PUSH_NEAR_OBJECT / res)))) if mask.any() else mask
        return mask, push_ok, occupied

    def object_value(self, hm, net_hm, seg) -> float:
        push_q, grasp_q = self.maps(net_hm)
        mask, push_ok, occupied = self._object_cells(hm, net_hm, seg)
        if not mask.any():
            return float("-inf")
        grasps, pushes = grasp_q[:, mask & occupied], push_q[:, push_ok]
        return float(max(grasps.max() if grasps.size else -np.inf, pushes.max() if pushes.size else -np.inf))

    def decide(self, hm, net_hm, seg, history: ObjectHistory, force: str | None = None, protected=None):
        """`force`: "GRASP" or "PUSH" to consider that primitive only (None: the higher Q).
        `protected`: cells (of `hm`) of the objects at their goal: no push whose fingers' stroke
        would reach one, nor a neighbour taller than TOPPLE_HEIGHT."""
        from scipy.ndimage import binary_dilation

        from tamp_rearr.policy.qnet import (grasps_with_fingers_on_map, push_angles, pushes_kept_inside, pushes_reaching,
                                            rotations_carrying_into)

        push_q, grasp_q = self.maps(net_hm)
        res = self.net_grid.resolution
        mask, push_ok, occupied = self._object_cells(hm, net_hm, seg)
        if self._fingers_on_map is None:
            self._fingers_on_map = grasps_with_fingers_on_map(mask.shape, res, FINGER_MIDDLE)
        grasp_ok = (mask & occupied)[None] & self._fingers_on_map
        for x, y, r in history.failed_grasps:
            self._mask_around(grasp_ok, x, y, r)
        if force == "PUSH":
            grasp_ok[:] = False
        if force == "GRASP":
            push_ok[:] = False
        if self._pushes_inside is None:
            self._pushes_inside = pushes_kept_inside(push_ok.shape, res, self.stroke.length + PUSH_EDGE_MARGIN, 0.0)
        push_ok = push_ok[None] & self._pushes_inside
        # No push into an object at its goal or a tall neighbour (config.TOPPLE_HEIGHT).
        keep_out = (net_hm.height > TOPPLE_HEIGHT) & ~binary_dilation(mask, iterations=2)
        if protected is not None:
            keep_out |= downsample_mask(protected & ~seg.mask, round(res / hm.grid.resolution), self.net_grid.shape)
        push_ok &= ~pushes_reaching(keep_out, res, self.stroke.length + PUSH_NEAR_OBJECT / 2)
        # Nor one that would carry the object itself into one, or off the map.
        push_ok &= ~rotations_carrying_into(mask, keep_out, res, self.stroke.length)[:, None, None]
        step = 2 * np.pi / len(push_angles())
        for x, y, theta in history.failed_pushes:  # not planned in this scene: not offered again
            self._mask_around(push_ok, x, y, int(np.round((theta % (2 * np.pi)) / step)))
        if not grasp_ok.any() and not push_ok.any():
            return None, {"selector": self.name, "proposal": "no valid cell"}
        g = np.where(grasp_ok, grasp_q, -np.inf)
        p = np.where(push_ok, push_q, -np.inf)
        choice, rule = None, ""
        if force is None and history.pushes_since_grasp >= MAX_PUSHES_BEFORE_GRASP and np.isfinite(g).any():
            # A clear grasp only: where neighbours are in the way of every grasp, a push may make room.
            choice = self._first_clear(hm, net_hm, seg, g.copy(), np.full_like(p, -np.inf), hold_back=False)
            if choice is not None:
                choice.best_push = float(p.max())  # the push it passed over, for the record
                rule = f"; a grasp after {history.pushes_since_grasp} pushes"
        if choice is None:
            choice = self._first_clear(hm, net_hm, seg, g, p)
        if choice is None:
            return None, {"selector": self.name,
                          "proposal": "every grasp would close on a neighbour too, every push's hand sweep one"}
        choice.push_map, choice.grasp_map = push_q, grasp_q
        why = (f"Q-map {choice.kind} q {choice.q:.3f} (best push {choice.best_push:.3f}, "
               f"best grasp {choice.best_grasp:.3f}{rule})")
        proposal = Proposal(choice.kind, choice.x, choice.y, choice.z, choice.theta, why)
        return proposal, {"selector": self.name, "proposal": why, "q": choice.summary(), "qchoice": choice}

    def _mask_around(self, ok, x: float, y: float, rotation: int | None) -> None:
        """Clear `ok` (rotations x cells) within FAILED_RADIUS of (x, y) at `rotation` and its
        two neighbours (None: at every rotation)."""
        gx, gy = self._cell_xy
        near = np.hypot(gx - x, gy - y) <= FAILED_RADIUS
        n = len(ok)
        for k in range(n) if rotation is None else [(rotation + j) % n for j in (-1, 0, 1)]:
            ok[k] &= ~near

    def _first_clear(self, hm, net_hm, seg, g, p, hold_back: bool = True):
        """The highest-Q action of the masked maps `g`, `p` (changed in place) whose grasp's
        open fingers would not come down on the object's own top, nor its pads close on a
        neighbour too or on the object's edge alone, and whose push's hand would not sweep a
        neighbour nor its closed fingers come down on one at the start (the heuristic's rules,
        by which the planner refuses such pushes). A grasp whose fingers or hand would meet a
        neighbour is held back: the best of those is taken only when nothing else is left, or
        after MAX_REJECTIONS, where otherwise the best push left is (`hold_back` False: never).
        None: nothing left."""
        from scipy.ndimage import label

        from tamp_rearr.policy.heuristic_actions import (MIN_NEIGHBOUR_HEIGHT, _grasp_meets, _push_hand_sweeps,
                                                         _push_start_blocked)
        from tamp_rearr.policy.qnet import select_action

        gx, gy = self._cell_xy
        others, blobs = _others(hm, seg.mask), None
        held_back = None  # the best grasp that passed all but the neighbour check
        for _ in range(MAX_REJECTIONS):
            if not np.isfinite(g).any() and not np.isfinite(p).any():
                return held_back
            choice = select_action(p, g, None, net_hm.height, self.net_grid)
            if choice.kind == "GRASP":
                # Above a fruit's middle, low enough for the pads to reach a shaft (as in training).
                choice.z = q_grasp_z(hm, seg.mask, Proposal("GRASP", choice.x, choice.y, choice.z, choice.theta, ""))
                grasp = Proposal("GRASP", choice.x, choice.y, choice.z, choice.theta, "")
                if not fingers_land_on(hm, seg.mask, grasp, inner=OPEN_FINGER_INNER, tolerance=0.0) and \
                        not closes_on_another(hm, others, grasp) and pads_straddle(hm, seg.mask, grasp):
                    # Fingers or hand against a neighbour as the heightmap shows it: the planner
                    # refuses most such grasps, so any clear action goes first (the heuristic
                    # ranks them last the same way).
                    if not _grasp_meets(hm, others, grasp, self.fixtures):
                        return choice
                    if held_back is None and hold_back:
                        held_back = choice
                maps = g
            else:
                if blobs is None:
                    # The object's own cells count for the hand too: the planner leaves out only
                    # what lies on the stroke's line (`_push_hand_sweeps` drops the blobs that
                    # reach it), and a Q-map push may start beside the object and move away. Over
                    # a sequenced mug 8.2 cm tall, such pushes were refused in turn (full-arm
                    # cell at e94a003, untrained network, 10 objects, episode 0). The band of
                    # cells mixing it with its surroundings stays out, so it is a blob of its own.
                    pushable = others | seg.mask
                    blobs, _ = label(pushable & (hm.height > MIN_NEIGHBOUR_HEIGHT))
                along = np.array([np.cos(choice.theta), np.sin(choice.theta)])
                if not _push_start_blocked(hm, choice.x, choice.y, along) and not _push_hand_sweeps(
                        hm, pushable, blobs, Proposal("PUSH", choice.x, choice.y, 0.0, choice.theta, ""),
                        self.fixtures, self.stroke):
                    return choice
                maps = p
            near = np.hypot(gx - choice.x, gy - choice.y) <= FAILED_RADIUS
            maps[choice.rotation] = np.where(near, -np.inf, maps[choice.rotation])
        if held_back is not None or not np.isfinite(p).any():
            return held_back
        return select_action(p, np.full_like(g, -np.inf), None, net_hm.height, self.net_grid)


def make_action_selector(kind: str, models_dir: Path, net_grid, fixtures=(), motion: MotionConfig | None = None):
    """`fixtures`: WorldConfig.fixtures_from_above, which the heuristic keeps the hand clear of;
    `motion`: the scenario's motion config, whose push the proposals are measured for."""
    stroke = PushStroke.of(motion) if motion is not None else PushStroke()
    if kind == "heuristic":
        return HeuristicActions(fixtures, stroke)
    if kind == "qnet":
        from tamp_rearr.policy.qnet import load_qnet

        return QMapActions(load_qnet(Path(models_dir) / "qnet.pt"), net_grid, stroke, fixtures)
    raise ValueError(f"unknown action selector {kind!r}; expected heuristic or qnet")
