"""Image-only GRASP and PUSH proposals for one segmented object, without learning.

This is the baseline the Q-maps must beat (issue: push and grasp Q-maps) and the agent's
action selector until Q-network weights exist: grasp the segment at its centroid across its
minor axis (the jaw's limit permitting), or at its rim when it is wider than the jaw (a bowl,
a mug seen from above); push it through its centroid towards the most open direction.
Everything comes from the heightmap and the segment (no simulator state).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import zip_longest

import numpy as np

from tamp_rearr.config import TOPPLE_HEIGHT, MotionConfig
from tamp_rearr.perception.segmentation import narrowest_seen_width, seen_cells

# m: the widest span measured in the heightmap that the open jaw (80 mm between the pads) is
# sent around. Spans read from the heightmap run 2-4 mm over the true width (cell size, the
# sides seen in perspective), so a 73 mm box measures ~77 mm and must still be tried.
JAW_LIMIT = 0.079
GRASP_DEPTH = 0.03  # m below the object's top where the finger pads close
MIN_Z = 0.012  # m: fingertips above the table
PUSH_BACK = 0.03  # m behind the object's edge where a push starts
# m of room that must stay between a pushed object's front and the edge of the camera's view
# (the workspace) after the push: an object shoved out of view is lost to the policy, and one
# shoved past the table's edge falls. A push that ends against a neighbour shoves it on by the
# stroke left, so it needs room for the neighbour too.
EDGE_ROOM = 0.02
NEIGHBOUR_ROOM = 0.08
# The top of the closed fingertips' contact band while pushing (TCP 2.5 cm above the table,
# pads reaching ~1 cm above it) and the object-table friction, for the tipping check.
PUSH_CONTACT_TOP = 0.035
PUSH_FRICTION = 0.7
# The closed jaw seen from above at a push's start: two fingers side by side across the push
# (26 mm each from the jaw's centre) and 22 mm along it; their tips are 15 mm above the table
# at push height, so anything seen higher than this (less a margin) is under them.
CLOSED_JAW_HALF_WIDTH, CLOSED_JAW_HALF_LENGTH = 0.027, 0.011
PUSH_TIP_HEIGHT = 0.012
# m beyond the stroke's travel within which an object at its goal counts as pushed into: a
# pudding box shoved with no room ahead tipped a mustard bottle standing on its goal (3-7
# objects, swap episode 2), and the episode was lost.
HOME_MARGIN = 0.01
# A neighbour taller than config.TOPPLE_HEIGHT topples when pushed into: a sugar box pushed with
# no room ahead knocked a standing mustard bottle over, which no grasp could then take (16-20
# selective episode 2). Pushes keep out of such neighbours as out of home objects.
# A neighbour lower than TOPPLE_HEIGHT topples too where it stands more than TIP_ASPECT times as tall as
# it is narrow: a box pushed into at height h tips once PUSH_FRICTION * h passes half its
# width, and a fruit pushed into it presses at 2.5-3.5 cm. Table 3, 20 objects, at 1baf4ae:
# an apple pushed with no room ahead into a sugar box standing on its side (8.9 cm tall, 3.8
# cm across) tipped it onto its face, 8.9 cm wide, wider than the jaw (episode 10, under two
# graphs; it ended 36 and 49 cm from its goal), and a plum pushed into a pudding box (8.9 by
# 3.5 cm) turned it over (accessibility episode 7). A potted meat can (8.2 by 5.0 cm, 1.6) or
# a soup can (10.1 by 6.6 cm) may still be pushed into. Widths as seen run 0.4-0.5 cm over the
# true ones (the sugar box above: 4.3 cm), so this is higher than the 1.5 that
# motion.primitives.TIPS_OVER_RATIO applies to a model's own footprint.
TIP_ASPECT = 1.8
PUSH_ALONG = np.radians(30.0)  # rad: how far off its length a tall thin object may be pushed
YAW_DODGE = np.radians(12.0)  # rad: the jaw turn tried when a neighbour blocks a finger
# The open fingers' footprint around the TCP (assets/panda.py: each finger is 22 mm wide and
# reaches from 42 to 66 mm off the jaw's centre when open; the first 3 mm are left to the span
# check, which reads the object's width more finely) and how far the fingertips reach below
# the TCP. A grasp whose fingers would come down on the object's own seen surface cannot
# straddle it: it is not proposed.
FINGER_FROM, FINGER_TO, FINGER_HALF_WIDTH = 0.045, 0.062, 0.010
# A Q-map grasp is made wherever its cell is, not about the object's centre where the span
# check reads the width, so its fingers are checked from their inner faces, with no height
# tolerance (action_selection.QMapActions): of 48 Q-map grasps made in three full-arm episodes
# (10 objects, shipped weights), this flags 6 of the 16 whose fingertips landed on the object
# and 1 of the 26 that held; from FINGER_FROM with the tolerance, none.
OPEN_FINGER_INNER = 0.042
FINGERTIP_BELOW_TCP = 0.0095
FINGER_HEIGHT_TOLERANCE = 0.005
# A rim grasp (object wider than the jaw) needs a wall to close on: the segment's inside,
# this far in from its outline, must lie this much below its top (a mug, a bowl), else the
# object is solid and the fingers would land on it.
RIM_INSET = 0.015
HOLLOW_DEPTH = 0.02
# For a segment cut off by the edge of view: its cells this far inside the cutting edges show
# where the object's extremes along the jaw's closing line are, and those extremes must lie
# within EDGE_EXTREME_TOLERANCE of the seen ones (see _closing_span_is_seen).
EDGE_INNER = 0.01
EDGE_EXTREME_TOLERANCE = 0.004
# A round object (fruit) seen from above is a dome: few of its cells lie near its top (rendered
# heightmaps: fruit 0.31-0.53 of the seen cells within 5 mm of the top; boxes, cans, cups 0.98
# and more; screwdrivers and the banana about 0.7). Pinched at its widest part, where the pads
# touch it 3 cm below the top, a ball turns freely about the line through the two contacts
# (point contact has no torsional friction) and its centre of mass, above that line, swings it
# over: an apple came out of a grasp upside down and rolled off its goal. The pads' lower edge
# is kept above the dome's middle instead (taken at half its height), and the ball hangs below.
# But then the pads touch it with their lower edge on its upper half, pressing it down and in,
# and a small fruit creeps down between the closing fingers and shoots out: held still on the
# empty table, a plum and a lemon were gone in 0.5-5.5 s (an apple and an orange, wider, held
# 6 s; docs/results.md, session 10). A fruit narrower than DOME_SMALL is taken with the pads
# straddling its middle: none slid, though at some jaw yaws it turned 20-70 degrees in 6 s.
DOME_BAND, DOME_TOP_FRACTION = 0.005, 0.6
DOME_MIDDLE_CLEARANCE = 0.005  # m between the pads' lower edge and the dome's middle
DOME_SMALL = 0.060  # m: seen width below which the pads straddle the middle instead (plum, lemon,
# peach, strawberry: 4.4-5.4 cm in a rendered scene; apple, orange 7.2-7.4; pear 6.3, not measured)
DOME_SMALL_CLEARANCE = -0.0025  # m: the pads' lower edge this far below a small dome's middle
DOME_MIN_DEPTH = 0.008  # m: the pads still close this far below the top
# What a grasp's hand meets besides its object, read from the heightmap (the motion planner,
# which keeps 2 mm between the robot and a neighbour, has the last word). In 16-20-object
# clutter the first proposal of 29 of 51 segments could not be planned, its fingers or hand
# against a neighbour, and each failed plan costs a step's attempt. Seen from above: the open
# fingers as above, 22 mm wide; the hand (assets/panda.py's collision mesh) 20.8 cm along the
# jaw's closing line and 6.3 cm across it, its underside 3.7 cm above the TCP. A neighbour is
# anything seen outside the object's mask (grown by the cells that mix the two) higher than
# the fingertips under a finger, or higher than the hand's underside under the hand.
FINGER_HALF_ALONG = 0.011
HAND_HALF_LENGTH, HAND_HALF_WIDTH, HAND_ABOVE_TCP = 0.104, 0.032, 0.037
NEIGHBOUR_MARGIN = 0.003  # m around the fingers and the hand
OWN_EDGE_CELLS = 2
MIN_NEIGHBOUR_HEIGHT = 0.004  # m: lower is the table
# A grasp whose pads would close on another object too (seen between them, within the pads'
# width, above the fingertips) is not proposed: the jaw squeezes both and carries whichever it
# holds. A grasp across the middle of a lying phillips screwdriver, with the flat screwdriver (a
# target) lying beside it inside the open jaw, lifted the flat one, which went to the bin as the
# phillips (16-20 selective and selective with swaps, episode 7 at db84833; replayed). A push
# parts them instead. Between the pads means within CAUGHT_HALF_SPAN of the jaw's centre: the
# open fingers' inner faces are 4.2 cm out, and a neighbour reaching the last centimetre before
# them is one a finger comes down on (the finger check's, offered last, as the heightmap may be
# wrong there). Fewer cells than MIN_CAUGHT_CELLS are the mixed cells at an outline.
CAUGHT_HALF_SPAN = 0.03
# The pads reach at least this far below the top of the object's part between them: a grasp's
# height comes from the object's top (or its dome), and across a thin part of a long object
# (a flat screwdriver's shaft, 1.2 cm high beside a 3.3 cm handle) the pads closed above it,
# on nothing, three times (Table 3, 20 objects, episode 0 at 36cf1b6).
PAD_OVERLAP = 0.008
MIN_CAUGHT_CELLS = 6
# A Q-map grasp's pads must close on the object to both sides of their middle line, this far
# at least (the heuristic grasps about the object's centre, so it always does). Where the
# object ends under the pads, they close on its edge and it slips out: in the full-arm Q-map
# cells at 735e9c7, e94a003 and 881323d (10 objects; scenes rebuilt from the step logs), no
# executed grasp whose object reached less than 5 mm past the middle line to one side held.
# This check flags 5 of the shipped network's 65 distinct grasps there (none held) and 27 of
# the untrained network's 52 (1 held); of the others, 47 of 60 and 13 of 25 held.
PAD_STRADDLE = 0.004
# Where every proposal has a neighbour in the way: the jaw turned in steps of pi / 16 about the
# centre (all 16 of the paper's rotations, a parallel jaw's theta and theta + pi being one),
# the clear ones nearest the minor axis first, this many at most.
EXTRA_YAWS = 16
MAX_EXTRA_YAWS = 2
# Where that finds nothing clear either, a long object (its length at least ELONGATED times its
# width: a marker, a tool, a box on its side) is also offered grasps nearer its ends, at these
# fractions of its half-length from the centre, the jaw straight and turned by YAW_DODGE, while
# the pads' centre stays END_INSET inside the end: a lying marker with an apple beside its middle
# had no grasp the planner could reach at its centre or 1.5 cm either side (16-20 selective
# episode 1) and stayed on the table, while seven grasps 4-6 cm from its centre could be planned.
# The heightmap's check is the cautious one there (it found every one of them in the way), so
# those it finds blocked are offered too, last.
ELONGATED = 2.0
END_SLIDES = (0.55, -0.55, 0.7, -0.7, 0.85, -0.85)
END_INSET = 0.005
# Where no grasp at the usual depth is clear, the pads may close higher, as shallow as
# SHALLOW_GRASP_DEPTH below the top (a rim grasp's depth), raised in RAISE_STEP steps until the
# hand's underside and the fingertips clear what stands beside: a cup 6.6 cm tall beside a pudding
# box standing 8.9 cm had its 3-cm-deep grasps refused at every yaw, the hand against the box,
# while grasps 1.1 cm below its top could be planned (Table 3, 10 objects, position graph,
# episode 1 at e3eeb47; replayed). Only for objects no taller than TOPPLE_HEIGHT, and not for a
# dome: a tall one held by its top pivots in the jaw, a fruit held above its middle slips out.
SHALLOW_GRASP_DEPTH = 0.012
RAISE_STEP = 0.003
MAX_RAISED = 3


@dataclass(frozen=True)
class PushStroke:
    """What the PUSH primitive will do, as the proposals must assume it: the stroke's length
    and the TCP's height over the table (the scenario's motion.push_length, push_height)."""

    length: float = MotionConfig.push_length
    height: float = MotionConfig.push_height

    @classmethod
    def of(cls, motion: MotionConfig) -> "PushStroke":
        return cls(motion.push_length, motion.push_height)


@dataclass(frozen=True)
class Proposal:
    """One action proposal in world coordinates (theta: jaw yaw for GRASP, direction for PUSH)."""

    kind: str  # "GRASP" or "PUSH"
    x: float
    y: float
    z: float
    theta: float
    why: str


def _top(hm, mask) -> float:
    return float(np.percentile(hm.height[mask], 95))


def _grasp_frame(hm, segment):
    """What a segment's grasp proposals are laid out from: its top, the seen part's centre,
    the seen cells about it, the jaw's angle across the object, the spans across and along
    it, whether it is hollow, and the grasp height."""
    mask = segment.mask
    top = _top(hm, mask)
    xs, ys = seen_cells(hm, mask)
    cx, cy = float(xs.mean()), float(ys.mean())  # the seen part's centre (no shadow bias)
    pts = np.stack([xs - cx, ys - cy], axis=1)
    # The narrowest direction near the mask's principal axes (second moments are a few degrees
    # off for a near-square box, and a few degrees cost millimetres of jaw clearance).
    angle = min(segment.angle + np.radians(np.arange(-15.0, 15.1, 1.5)),
                key=lambda a: np.ptp(pts @ np.array([-np.sin(a), np.cos(a)])))
    major = np.array([np.cos(angle), np.sin(angle)])
    minor = np.array([-major[1], major[0]])
    span_minor = float(np.ptp(pts @ minor)) + hm.grid.resolution
    span_major = float(np.ptp(pts @ major)) + hm.grid.resolution
    hollow = _is_hollow(hm, mask, top)
    z = max(MIN_Z, top - GRASP_DEPTH)
    z = max(z, dome_grasp_z(hm, mask, top, hollow) or z)
    return top, (cx, cy), pts, float(angle), span_minor, span_major, hollow, z


def end_grasps(hm, segment) -> list[Proposal]:
    """The grasps nearer a long object's ends that `grasp_proposals` falls back on when every
    grasp nearer its middle meets a neighbour, whether or not one does (for benchmarks of
    what such grasps do)."""
    _, centre, pts, angle, _, span_major, _, z = _grasp_frame(hm, segment)
    return _end_grasps(hm, segment.mask, pts, centre, z, angle, span_major, _observed(hm, segment.mask))


def grasp_proposals(hm, segment, fixtures=()) -> list[Proposal]:
    """Top-down grasps of a segment, best first: those clear of neighbours and `fixtures`
    (WorldConfig.fixtures_from_above) as the heightmap shows them ahead of the rest."""
    mask = segment.mask
    top, (cx, cy), pts, angle, span_minor, span_major, hollow, z = _grasp_frame(hm, segment)
    major = np.array([np.cos(angle), np.sin(angle)])
    out = []

    def span_across(a):  # the width the jaw closes on at jaw yaw a (closing along a - pi/2)
        return float(np.ptp(pts @ np.array([np.sin(a), -np.cos(a)]))) + hm.grid.resolution

    # The jaw closes along the TCP's y axis, at yaw - pi/2: across the minor axis is yaw = major
    # angle.
    if span_minor <= JAW_LIMIT:
        out.append(Proposal("GRASP", cx, cy, z, float(angle), "minor axis"))
        # Where that one is blocked (a neighbour where a finger goes down, the wrist's limit):
        # the jaw turned a little while it still clears the object by a centimetre, and the
        # jaw slid along a long object, in turn.
        dodges = [Proposal("GRASP", cx, cy, z, float(angle + t), f"minor axis turned {np.degrees(t):+.0f} deg")
                  for t in (YAW_DODGE, -YAW_DODGE) if span_across(angle + t) <= JAW_LIMIT - 0.01]
        slides = []
        for t in (-0.25, 0.25):
            p = np.array([cx, cy]) + t * 0.5 * span_major * major
            slides.append(Proposal("GRASP", float(p[0]), float(p[1]), z, float(angle), f"minor axis, {t:+.2f}"))
        for pair in zip_longest(dodges, slides):
            out += [q for q in pair if q is not None]
    for turn, why in ((np.pi / 2, "major axis"), (np.pi / 4, "diagonal"), (-np.pi / 4, "other diagonal")):
        if span_across(angle + turn) <= JAW_LIMIT:
            out.append(Proposal("GRASP", cx, cy, z, float(angle + turn), why))
    if span_minor > JAW_LIMIT and hollow:
        # Too wide for the jaw: straddle the rim, the fingers across the wall; the four
        # diagonals after the four sides (a bowl among neighbours had its four side grasps
        # refused by the planner in every look and was left on the table: Table 3, 20
        # objects, position graph, episode 3 at 36cf1b6).
        z = max(MIN_Z, top - 0.012)
        for angle in np.radians([180.0, 90.0, 270.0, 0.0, 135.0, 45.0, 225.0, 315.0]):
            d = np.array([np.cos(angle), np.sin(angle)])
            reach = float(np.max(pts @ d)) - 0.006
            p = np.array([cx, cy]) + reach * d
            out.append(Proposal("GRASP", float(p[0]), float(p[1]), z, float(angle + np.pi / 2), "rim"))
    out = [pads_reach(hm, mask, p) for p in out]
    seen = _observed(hm, mask)  # not closed: a closing would erode the cells on the border
    others = _others(hm, mask)  # once per segment: a dilation of the whole grid
    out = [p for p in out if not fingers_land_on(hm, mask, p) and _closing_span_is_seen(hm, seen, p.theta)
           and not closes_on_another(hm, others, p)]
    clear = [p for p in out if not _grasp_meets(hm, others, p, fixtures)]
    extra, turned = [], []
    if not clear and span_minor <= JAW_LIMIT:
        turns = sorted((k * np.pi / EXTRA_YAWS for k in range(1, EXTRA_YAWS)), key=lambda t: min(t, np.pi - t))
        for t in turns:
            deg = np.degrees(t if t <= np.pi / 2 else t - np.pi)
            p = pads_reach(hm, mask, Proposal("GRASP", cx, cy, z, float(angle + t), f"minor axis turned {deg:+.0f} deg"))
            if any(_jaw_angle(p.theta - q.theta) < np.radians(3.0) and np.hypot(p.x - q.x, p.y - q.y) < 1e-6
                   for q in out):
                continue  # already proposed (and blocked)
            if span_across(p.theta) > JAW_LIMIT or fingers_land_on(hm, mask, p) or \
                    not _closing_span_is_seen(hm, seen, p.theta):
                continue
            turned.append(p)  # (the raised grasps below start from these too)
            if len(extra) < MAX_EXTRA_YAWS and span_across(p.theta) <= JAW_LIMIT - 0.01 and \
                    not _grasp_meets(hm, others, p, fixtures) and not closes_on_another(hm, others, p):
                extra.append(replace(p, why=f"{p.why}, clear"))
    raised = []
    if not clear and not extra and top <= TOPPLE_HEIGHT and dome_grasp_z(hm, mask, top, hollow) is None:
        # (A turn of the jaw whose fingers miss a neighbour the hand crosses may clear it raised.)
        raised = _raised_grasps(hm, mask, out + turned, top, others, fixtures)
    ends = []
    if not clear and not extra and not raised and span_minor <= JAW_LIMIT and span_major >= ELONGATED * span_minor:
        ends = [p for p in _end_grasps(hm, mask, pts, (cx, cy), z, angle, span_major, seen)
                if not closes_on_another(hm, others, p)]
        extra = [p for p in ends if not _grasp_meets(hm, others, p, fixtures)]
    # Clear of neighbours first; the blocked ones stay, last (the heightmap can be wrong: a tall
    # neighbour's shadow is filled from its top).
    return clear + extra + raised + [p for p in out if p not in clear] + [p for p in ends if p not in extra]


def _raised_grasps(hm, mask, proposals, top: float, others, fixtures) -> list[Proposal]:
    """For each of `proposals` (all in a neighbour's way), the same grasp at the lowest height,
    RAISE_STEP above the next, at which it clears the neighbours: up to SHALLOW_GRASP_DEPTH below
    the object's `top`, and no higher than its pads still reach the part between them
    (`pads_reach`); MAX_RAISED at most."""
    out = []
    for p in proposals:
        highest = min(top - SHALLOW_GRASP_DEPTH, pads_reach(hm, mask, replace(p, z=top)).z)
        for z in np.arange(p.z + RAISE_STEP, highest + 1e-9, RAISE_STEP):
            q = replace(p, z=float(z), why=f"{p.why}, raised {100 * (z - p.z):.1f} cm")
            if not _grasp_meets(hm, others, q, fixtures) and not closes_on_another(hm, others, q):
                out.append(q)
                break
        if len(out) == MAX_RAISED:
            break
    return out


def _end_grasps(hm, mask, pts, centre, z, angle, span_major, seen) -> list[Proposal]:
    """Grasps across a long object nearer its ends (`END_SLIDES`), the jaw across its minor axis
    and turned by +-YAW_DODGE, where the object under the pads fits the jaw and the fingers
    would not come down on it. `pts`: the seen cells about `centre`; `seen`: the observed cells."""
    major = np.array([np.cos(angle), np.sin(angle)])
    half = 0.5 * span_major
    out = []
    for t in END_SLIDES:
        along = t * half
        if abs(along) > half - END_INSET:
            continue  # the pads would close past the object's end
        band = pts[np.abs(pts @ major - along) <= FINGER_HALF_ALONG]  # the cells between the pads
        if len(band) < 2:
            continue
        x, y = np.asarray(centre) + along * major
        for turn, why in ((0.0, ""), (YAW_DODGE, " turned +12 deg"), (-YAW_DODGE, " turned -12 deg")):
            a = angle + turn
            closing = np.array([np.sin(a), -np.cos(a)])
            if np.ptp(band @ closing) + hm.grid.resolution > (JAW_LIMIT if turn == 0.0 else JAW_LIMIT - 0.01):
                continue
            p = pads_reach(hm, mask, Proposal("GRASP", float(x), float(y), z, float(a), f"minor axis, {t:+.2f}{why}"))
            if not fingers_land_on(hm, mask, p) and _closing_span_is_seen(hm, seen, p.theta):
                out.append(p)
    # Nearest the object's weight first (its cells weighted by their height, the volume above
    # them): held far from it, a long object pivots in the jaw. A flat screwdriver held by its
    # shaft hung 53 degrees and could not be set down where it was meant to go (Table 3, 10
    # objects, episode 2).
    rows, cols = np.nonzero(mask)
    heights = hm.height[rows, cols].astype(float)
    if heights.sum() > 0:
        xs, ys = hm.grid.to_world(rows, cols)
        weight = float(np.sum(heights * ((xs - centre[0]) * major[0] + (ys - centre[1]) * major[1])) / heights.sum())
        out.sort(key=lambda q: abs((q.x - centre[0]) * major[0] + (q.y - centre[1]) * major[1] - weight))
    return out


def _jaw_angle(a: float) -> float:
    """|a| as an angle between two jaw lines (theta and theta + pi are one grasp)."""
    return abs((a + np.pi / 2) % np.pi - np.pi / 2)


def neighbour_in_the_way(hm, mask, p: Proposal, fixtures=()) -> bool:
    """Whether grasp `p`'s open fingers would come down on a neighbour, or its hand would
    reach one or a fixture (`fixtures`: WorldConfig.fixtures_from_above, the bin's walls), as far
    as the heightmap shows (cells outside it are not known, so not counted)."""
    return _grasp_meets(hm, _others(hm, mask), p, fixtures)


def _grasp_meets(hm, other, p: Proposal, fixtures) -> bool:
    """`neighbour_in_the_way` with the cells that are not the object's (`_others`) given."""
    close = np.array([np.sin(p.theta), -np.cos(p.theta)])
    m = NEIGHBOUR_MARGIN
    parts = [(side * close, (FINGER_FROM - m, FINGER_TO + m), FINGER_HALF_ALONG + m, p.z - FINGERTIP_BELOW_TCP)
             for side in (1.0, -1.0)]
    parts.append((close, (-HAND_HALF_LENGTH - m, HAND_HALF_LENGTH + m), HAND_HALF_WIDTH + m, p.z + HAND_ABOVE_TCP))
    return any(_higher_than(hm, other, fixtures, p.x, p.y, u, across, (-half, half), bottom)
               for u, across, half, bottom in parts)


def pads_reach(hm, mask, p: Proposal) -> Proposal:
    """`p` lowered, where needed, until its pads reach PAD_OVERLAP below the top of the object's
    cells between them (never below MIN_Z); unchanged where too few of them are seen."""
    close = np.array([np.sin(p.theta), -np.cos(p.theta)])
    rows, cols, keep = _rectangle_cells(hm.grid, p.x, p.y, close, (-CAUGHT_HALF_SPAN, CAUGHT_HALF_SPAN),
                                        (-FINGER_HALF_ALONG, FINGER_HALF_ALONG))
    rows, cols = rows[keep], cols[keep]
    on = mask[rows, cols]
    if np.count_nonzero(on) < MIN_CAUGHT_CELLS:
        return p
    local = float(np.percentile(hm.height[rows[on], cols[on]], 95))
    z = max(MIN_Z, local + FINGERTIP_BELOW_TCP - PAD_OVERLAP)
    return replace(p, z=z) if z < p.z else p


def q_grasp_z(hm, mask, p: Proposal) -> float:
    """The TCP height at which a Q-map grasp `p` (its z from `qnet.grasp_height`) is made, on
    the 2 mm heightmap with the grasped object's `mask`: raised for a round fruit, pinched at
    its widest part it turns over in the jaw (the heuristic's dome rule); lowered where the
    pads would not reach the part between them (a screwdriver's shaft). The Q-map selector
    and the Q-network's training both grasp at it, so the Q-values learned are those of the
    grasps made."""
    z = max(p.z, dome_grasp_z(hm, mask) or p.z)
    return pads_reach(hm, mask, replace(p, z=z)).z


def closes_on_another(hm, other, p: Proposal) -> bool:
    """Whether grasp `p`'s pads would close on something besides the object: at least
    MIN_CAUGHT_CELLS seen cells of `other` (`_others`) between the open fingers (within
    CAUGHT_HALF_SPAN of the centre), within the pads' width, higher than the fingertips."""
    close = np.array([np.sin(p.theta), -np.cos(p.theta)])
    rows, cols, keep = _rectangle_cells(hm.grid, p.x, p.y, close, (-CAUGHT_HALF_SPAN, CAUGHT_HALF_SPAN),
                                        (-FINGER_HALF_ALONG, FINGER_HALF_ALONG))
    rows, cols = rows[keep], cols[keep]
    near = other[rows, cols]
    high = hm.height[rows[near], cols[near]] > max(p.z - FINGERTIP_BELOW_TCP, MIN_NEIGHBOUR_HEIGHT)
    return int(np.count_nonzero(high)) >= MIN_CAUGHT_CELLS


def pads_straddle(hm, mask, p: Proposal, margin: float = PAD_STRADDLE) -> bool:
    """Whether the object (`mask`) stands between grasp `p`'s open fingers higher than the
    fingertips on both sides of the pads' middle line, at least `margin` out to each side
    within the pads' width: at least MIN_CAUGHT_CELLS such cells each side."""
    close = np.array([np.sin(p.theta), -np.cos(p.theta)])
    tip = p.z - FINGERTIP_BELOW_TCP
    for side in ((margin, FINGER_HALF_ALONG), (-FINGER_HALF_ALONG, -margin)):
        rows, cols, keep = _rectangle_cells(hm.grid, p.x, p.y, close, (-OPEN_FINGER_INNER, OPEN_FINGER_INNER), side)
        rows, cols = rows[keep], cols[keep]
        on = mask[rows, cols]
        if np.count_nonzero(hm.height[rows[on], cols[on]] > tip) < MIN_CAUGHT_CELLS:
            return False
    return True


def _push_hand_sweeps(hm, others, blobs, p: Proposal, fixtures, stroke: PushStroke = PushStroke()) -> bool:
    """Whether push `p`'s hand, its body above the closed fingers, would sweep a neighbour or a
    fixture over the stroke (the motion planner refuses such a push). What the fingers meet is
    meant to be pushed, the object and whatever stands in its way alike; the hand's body, 6 cm
    up and 21 cm across the push, is not. `others`: the cells not the object's (`_others`);
    `blobs`: the connected pieces of those that stand on the table, labelled."""
    d = np.array([np.cos(p.theta), np.sin(p.theta)])
    m = NEIGHBOUR_MARGIN
    # What stands on the stroke's line is pushed along (the planner leaves out of the hand's
    # check every object within 1.5 cm of it): the blobs that reach the line.
    rows, cols, keep = _rectangle_cells(hm.grid, p.x, p.y, d, (0.0, stroke.length + 0.03), (-0.015, 0.015))
    pushed_along = np.unique(blobs[rows[keep], cols[keep]])
    other = others & ~np.isin(blobs, pushed_along[pushed_along > 0])
    # The jaw closes across the push: the hand's length lies across the stroke.
    return _higher_than(hm, other, fixtures, p.x, p.y, d, (-HAND_HALF_WIDTH - m, stroke.length + HAND_HALF_WIDTH + m),
                        (-HAND_HALF_LENGTH - m, HAND_HALF_LENGTH + m), stroke.height + HAND_ABOVE_TCP)


def _others(hm, mask):
    """Cells that are not the object's: outside its mask grown by the cells mixing it with its
    surroundings."""
    from scipy.ndimage import binary_dilation

    return ~binary_dilation(mask, iterations=OWN_EDGE_CELLS)


def _higher_than(hm, other, fixtures, x, y, u, u_range, v_range, bottom: float) -> bool:
    """Whether anything in the rectangle u_range x v_range of the frame at (x, y) with first
    axis u stands higher than `bottom`: a seen cell of `other`, or a fixture."""
    px, py = _rectangle_points(hm.grid, x, y, u, u_range, v_range)
    rows, cols = hm.grid.to_cell(px, py)
    keep = hm.grid.inside(rows, cols)
    rows, cols = rows[keep], cols[keep]
    near = other[rows, cols]
    if np.any(hm.height[rows[near], cols[near]] > max(bottom, MIN_NEIGHBOUR_HEIGHT)):
        return True
    return any(top > bottom and np.any((px >= x0) & (px <= x1) & (py >= y0) & (py <= y1))
               for x0, x1, y0, y1, top in fixtures)


def _closing_span_is_seen(hm, seen, theta: float) -> bool:
    """For a segment cut off by the heightmap's edge (the object reaches out of the workspace),
    whether what the jaw at yaw `theta` closes on is seen: both of the segment's extremes along
    the closing line are reached, within EDGE_EXTREME_TOLERANCE, by cells EDGE_INNER or more
    inside the cutting edges. A convex object's extreme that lies inside the view is its own, so
    the hidden part adds nothing to the span; an extreme seen only at the edge may go on beyond
    it. A lemon at the far edge, its long side cut short, was taken across that side and shoved
    out of view: that side's extreme is the edge. A pudding box standing across the near edge
    by 2 mm was given no grasp while only jaws closing along the edge passed (across the edge
    it is 11 cm long), and was left on the table (Table 3, 20 objects, graph none, episode 1 at
    1baf4ae): across its 3.5 cm side, both faces are seen away from the edge. `seen`: the cells
    of the segment that the camera saw (`_observed`). A tall object standing near the edge,
    wholly inside, reaches it only with its filled-in shadow; taken for cut off, a mustard
    bottle and a pudding box by the near edge had no grasp proposed and were left on the table
    (16-20 objects, selective episode 2, in three sessions' runs)."""
    h, w = seen.shape
    rows, cols = np.nonzero(seen)
    margin = max(1, int(round(EDGE_INNER / hm.grid.resolution)))
    inner = np.ones(len(rows), bool)
    for cut, distance in ((seen[:, 0].any(), cols), (seen[:, -1].any(), w - 1 - cols),
                          (seen[0, :].any(), rows), (seen[-1, :].any(), h - 1 - rows)):
        if cut:
            inner &= distance >= margin
    if inner.all():
        return True  # not cut off
    if not inner.any():
        return False
    x, y = hm.grid.to_world(rows, cols)
    along = x * np.sin(theta) - y * np.cos(theta)  # the closing line (sin t, -cos t)
    return (along[inner].min() - along.min() <= EDGE_EXTREME_TOLERANCE and
            along.max() - along[inner].max() <= EDGE_EXTREME_TOLERANCE)


def dome_grasp_z(hm, mask, top: float | None = None, hollow: bool | None = None) -> float | None:
    """For a round solid object (a dome, see DOME_TOP_FRACTION), the lowest TCP height at which
    the pads close above its middle; None for any other. Both selectors raise their grasps to it."""
    top = _top(hm, mask) if top is None else top
    hollow = _is_hollow(hm, mask, top) if hollow is None else hollow
    if hollow or not _is_dome(hm, mask, top):
        return None
    clearance = DOME_SMALL_CLEARANCE if narrowest_seen_width(hm, mask) < DOME_SMALL else DOME_MIDDLE_CLEARANCE
    return min(top / 2 + FINGERTIP_BELOW_TCP + clearance, top - DOME_MIN_DEPTH)


def _is_dome(hm, mask, top: float) -> bool:
    """Whether a solid segment is rounded on top (a ball, a fruit) rather than flat-topped, from
    how few of its seen cells lie within DOME_BAND of its top (a hollow one's rim would pass
    too: the caller rules those out)."""
    seen = _observed(hm, mask)
    if seen.sum() < 10:
        return False
    return float(np.mean(hm.height[seen] > top - DOME_BAND)) < DOME_TOP_FRACTION


def _observed(hm, mask):
    """The mask's cells that the camera saw (all of them where the heightmap does not say)."""
    return mask if hm.observed is None else mask & hm.observed


def _is_hollow(hm, mask, top: float) -> bool:
    from scipy.ndimage import binary_erosion

    inside = _observed(hm, binary_erosion(mask, iterations=max(1, int(round(RIM_INSET / hm.grid.resolution)))))
    if inside.sum() < 10:
        return False
    return float(np.median(hm.height[inside])) < top - HOLLOW_DEPTH


def fingers_land_on(hm, mask, p: Proposal, inner: float = FINGER_FROM,
                    tolerance: float = FINGER_HEIGHT_TOLERANCE) -> bool:
    """Whether the open fingers of grasp `p` would come down on the object's own seen surface
    (`mask`) more than `tolerance` above the fingertips' grasp height, between `inner` and
    FINGER_TO off the jaw's centre. Neighbours are the motion planner's to check."""
    close = np.array([np.sin(p.theta), -np.cos(p.theta)])  # the jaw closes along this
    seen = _observed(hm, mask)
    limit = p.z - FINGERTIP_BELOW_TCP + tolerance
    for side in (1.0, -1.0):
        rows, cols, keep = _rectangle_cells(hm.grid, p.x, p.y, side * close, (inner, FINGER_TO),
                                            (-FINGER_HALF_WIDTH, FINGER_HALF_WIDTH))
        rows, cols = rows[keep], cols[keep]
        on = seen[rows, cols]
        if np.any(hm.height[rows[on], cols[on]] > limit):
            return True
    return False


def _rectangle_points(grid, x: float, y: float, u: np.ndarray, u_range, v_range):
    """World (x, y) points at the grid's resolution over the rectangle u_range x v_range (m) of
    the frame at (x, y) whose first axis is the unit vector u (the second is u turned by +90 deg)."""
    v = np.array([-u[1], u[0]])
    a, b = np.meshgrid(np.arange(u_range[0], u_range[1] + 1e-9, grid.resolution),
                       np.arange(v_range[0], v_range[1] + 1e-9, grid.resolution))
    a, b = a.ravel(), b.ravel()
    return x + a * u[0] + b * v[0], y + a * u[1] + b * v[1]


def _rectangle_cells(grid, x: float, y: float, u: np.ndarray, u_range, v_range):
    """Heightmap cells (rows, cols, and which lie inside the grid) of `_rectangle_points`."""
    rows, cols = grid.to_cell(*_rectangle_points(grid, x, y, u, u_range, v_range))
    return rows, cols, grid.inside(rows, cols)


def topples_when_pushed_into(segment) -> bool:
    """Whether an object stands so tall for its narrowest seen width (TIP_ASPECT), and taller
    than the fingers' contact band, that an object pushed into it would tip it over. Pushes
    keep out of such neighbours as out of those taller than TOPPLE_HEIGHT (the agent passes
    their cells with `protected`). False where the width was not measured."""
    return segment.narrowest is not None and \
        segment.max_height > max(PUSH_CONTACT_TOP, TIP_ASPECT * segment.narrowest)


def push_proposals(hm, segment, min_height: float = 0.006, fixtures=(),
                   stroke: PushStroke = PushStroke(), protected=None) -> list[Proposal]:
    """Pushes through the segment's centroid, the direction with the most free space first;
    those whose start is blocked, that may tip the object, or whose hand would sweep a
    neighbour or one of `fixtures` (WorldConfig.fixtures_from_above) behind the rest. An object
    standing taller than TOPPLE_HEIGHT gets none.
    `stroke`: the PUSH primitive's length and height, which the proposals are measured for.
    `protected`: heightmap cells of objects already at their goal (the agent adds those of
    neighbours that `topples_when_pushed_into`); no push that would carry the object into one,
    or into a neighbour taller than TOPPLE_HEIGHT, is offered."""
    from scipy.ndimage import label

    if segment.max_height > TOPPLE_HEIGHT:
        # A standing object this tall topples when pushed as when pushed into: a push of a
        # standing mustard bottle (its footprint wide enough for the tipping rule below) knocked
        # it over, a target that top-down grasps cannot stand up again (16-20 selective
        # episode 3). Not pushed at all.
        return []
    occupied = hm.height > min_height
    occupied &= ~segment.mask
    grid = hm.grid
    others = _others(hm, segment.mask)  # for the hand's sweep, once for all eight directions
    # What the pushed object must not be shoved into: objects at their goal, tall neighbours.
    keep_out = others & (hm.height > TOPPLE_HEIGHT)
    if protected is not None:
        keep_out |= protected & ~segment.mask
    blobs, _ = label(others & (hm.height > MIN_NEIGHBOUR_HEIGHT))
    cx, cy = segment.world_xy
    rows, cols = np.nonzero(segment.mask)
    xs, ys = grid.to_world(rows, cols)
    pts = np.stack([xs - cx, ys - cy], axis=1)
    minor = np.array([-np.sin(segment.angle), np.cos(segment.angle)])
    seen = np.stack(seen_cells(hm, segment.mask), axis=1)
    width = float(np.ptp(seen @ minor)) + grid.resolution
    tippy = segment.max_height > PUSH_CONTACT_TOP and PUSH_FRICTION * PUSH_CONTACT_TOP > width / 2
    scored = []
    for angle in np.arange(8) * np.pi / 4:
        d = np.array([np.cos(angle), np.sin(angle)])
        # Free length ahead of the object along d (stop at another object or the workspace edge).
        ahead = float(np.max(pts @ d))
        free = 0.0
        for s in np.arange(0.01, 0.15, 0.01):
            x, y = cx + (ahead + s) * d[0], cy + (ahead + s) * d[1]
            r, c = grid.to_cell(x, y)
            if not grid.inside(r, c) or occupied[r, c]:
                break
            free = s
        back = float(np.max(pts @ -d)) + PUSH_BACK
        sx, sy = cx - back * d[0], cy - back * d[1]
        start_blocked = _push_start_blocked(hm, sx, sy, d)
        # A box pushed at height h tips rather than slides when friction * h exceeds half its
        # depth along the push, and a box pushed off its axis turns its broad face to the
        # fingers: a tall thin one is pushed along its length only.
        off_axis = abs((angle - segment.angle + np.pi / 2) % np.pi - np.pi / 2)
        tips = tippy and off_axis > PUSH_ALONG
        travel = stroke.length - PUSH_BACK  # how far the object moves if nothing stops it
        needed = travel + (EDGE_ROOM if free >= travel else NEIGHBOUR_ROOM)
        if _room_to_edge(grid, cx, cy, ahead, d) < needed:
            # Towards the edge of view: not offered at all. Ranked last, such pushes were still
            # taken when nothing else could be planned, and in 17-object clutter they shoved the
            # object, or the neighbour it was pushed into, out of view: a lemon, a sugar box, a
            # cup and a Rubik's cube (a target already home) in one episode, each a lost episode.
            continue
        if _sweeps_into(grid, keep_out, pts + (cx, cy), d, travel + HOME_MARGIN):
            # Into an object already at its goal, or a tall one: not offered at all. Ranked
            # last, such pushes were still taken once the planner had refused the rest, and in
            # one swap episode three of them each knocked objects at their goal off it.
            continue
        push = Proposal("PUSH", float(sx), float(sy), 0.0, float(angle), f"free {free:.2f} m" + (", may tip it" if tips else ""))
        # A hand that would sweep a neighbour ranks behind every other push: the planner refuses it.
        swept = _push_hand_sweeps(hm, others, blobs, push, fixtures, stroke)
        if swept:
            push = replace(push, why=push.why + ", the hand would sweep a neighbour")
        score = free - (0.3 if start_blocked else 0.0) - (0.2 if tips else 0.0) - (0.5 if swept else 0.0)
        scored.append((score, push))
    scored.sort(key=lambda item: -item[0])
    return [p for _, p in scored]


def _sweeps_into(grid, protected, cells_xy: np.ndarray, d: np.ndarray, reach: float) -> bool:
    """Whether the object's cells (`cells_xy`, world x, y), slid along d by up to `reach`,
    cover any `protected` cell: what a push would shove it into (and shove on)."""
    if not protected.any():
        return False
    step = grid.resolution
    for s in np.arange(step, reach + step / 2, step):
        rows, cols = grid.to_cell(cells_xy[:, 0] + s * d[0], cells_xy[:, 1] + s * d[1])
        keep = grid.inside(rows, cols)
        if protected[rows[keep], cols[keep]].any():
            return True
    return False


def _push_start_blocked(hm, sx: float, sy: float, d: np.ndarray) -> bool:
    """Whether the closed fingers, coming down at a push's start (sx, sy), would land on
    something (anything seen above their tips there) or outside the heightmap. The motion
    planner refuses such a push; ranked last, it is not the first one offered."""
    rows, cols, inside = _rectangle_cells(hm.grid, sx, sy, d, (-CLOSED_JAW_HALF_LENGTH, CLOSED_JAW_HALF_LENGTH),
                                          (-CLOSED_JAW_HALF_WIDTH, CLOSED_JAW_HALF_WIDTH))
    if not inside.all():
        return True
    high = hm.height[rows, cols] > PUSH_TIP_HEIGHT
    if hm.observed is not None:
        # A tall object's shadow (cells filled from its top) hides the table behind it, where
        # a push towards the middle starts: unseen is not taken for blocked.
        high &= hm.observed[rows, cols]
    return bool(np.any(high))


def _room_to_edge(grid, cx: float, cy: float, ahead: float, d: np.ndarray) -> float:
    """Distance (m) from the object's front (`ahead` from its centre along d) to the edge of
    the heightmap, i.e. of the camera's view of the workspace."""
    room = np.inf
    for c, dc, (lo, hi) in ((cx, d[0], grid.x_range), (cy, d[1], grid.y_range)):
        if dc > 1e-9:
            room = min(room, (hi - c) / dc)
        elif dc < -1e-9:
            room = min(room, (lo - c) / dc)
    return float(room - ahead)
