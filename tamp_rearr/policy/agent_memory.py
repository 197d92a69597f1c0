"""What the agent remembers across its decisions in one episode (`AgentMemory`), and that
memory as JSON (`memory_to_json`, `memory_from_json`): each step of a logged episode carries the
memory the agent decided it with, so `tamp-rearr from-step` goes on from a step as the agent
stood then, not with a fresh memory that has forgotten what it tried and set aside.

The JSON form is tagged so that it comes back as it went: sets, tuples (failed pushes are
compared as tuples), dictionaries with keys other than strings (goal indices, key pairs) and
each object's `ObjectHistory`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from tamp_rearr.policy.action_selection import ObjectHistory


@dataclass
class AgentMemory:
    attempts: dict = field(default_factory=dict)  # object key -> actions spent on it
    histories: dict = field(default_factory=dict)  # object key -> ObjectHistory
    buffered: set = field(default_factory=set)  # keys of objects sitting in a buffer spot
    # Keys of objects that wait for their goal spot: buffered ones whose spot is still blocked
    # by something the agent cannot move, and ones with their spot taken and no buffer spot
    # free. Skipped until some action changes the scene (picking them up would only carry
    # them from one buffer to the next, or put them back).
    deferred: set = field(default_factory=set)
    # Keys of objects none of whose grasps could be planned in this scene (neighbours in the
    # way, joint limits): the next object in the sequencer's order gets its turn before any
    # of them is pushed. In 17-object clutter one such object took five rounds of four failed
    # grasps and a push while the next in order could be grasped at once.
    grasp_blocked: set = field(default_factory=set)
    # Goal index -> a heightmap cell on that goal object, where it was last matched or placed:
    # the goal matching keeps an identity there that appearance alone would lose (an object
    # placed turned is seen from another side).
    whereabouts: dict = field(default_factory=dict)
    # Object key -> goal indices it stepped aside for: set down aside rather than placed turned
    # onto their goal spots. It waits until those are home (or out of attempts), then may take
    # the turns it left out.
    yielded: dict = field(default_factory=dict)
    # Object key -> (decisions in a row in which none of its grasps could be planned, its
    # executed grasps and pushes then): when to make room for it.
    blocked_rounds: dict = field(default_factory=dict)
    # Neighbour key -> (the key of the object it is to make room for, the (x, y) to keep clear of:
    # the object's, or its goal spot's, and why: ROOM_FOR_HAND or RESTS_ON_IT) (taken at the
    # next decision).
    make_room: dict = field(default_factory=dict)
    room_asked: dict = field(default_factory=dict)  # object key -> neighbour keys asked to make room
    # Keys of neighbours that could not make room when asked (no buffer spot free, only a push
    # to offer, or nothing): not asked again until some action changes the scene.
    could_not_make_room: set = field(default_factory=set)
    # Neighbour key -> (the key it was moved aside for, that object's executed grasps and pushes
    # then): it waits until that object has moved.
    aside_for: dict = field(default_factory=dict)
    # Object key -> the (x, y) of the spots it was to be set aside at that the planner refused
    # (a place pose beyond the joint limits, the hand against a neighbour): later buffer spots
    # for it keep away from them. Without it, the same refused spot came first in each decision
    # and the object went there and back four times.
    refused_spots: dict = field(default_factory=dict)
    # Key of an object not in the goal -> (x, y, mean red, green, blue, height) where and as it
    # was last seen (or set down by the agent): whose key a segment takes at the next look.
    looks: dict = field(default_factory=dict)
    # Object key -> (attempts spent taking it up only to set it aside again because every
    # placement at its goal met a neighbour, the (x, y) of that goal placement, times those
    # attempts were given back): when an action changes the scene near that goal spot, they
    # are given back (`SelectiveRearrangementAgent._crowded_out_back`).
    crowded_out: dict = field(default_factory=dict)
    # Keys of objects just set aside from a crowded goal spot (their spot in `crowded_out`):
    # they wait, the other objects first, until an action on another object lands near that
    # spot. Taken up again at once, a large marker was refused at its goal and set aside four
    # times over, 40 steps, while the sugar box that crowded it (itself set aside there before)
    # came after it in the sequencer's order.
    crowded_waits: set = field(default_factory=set)
    goal_placements: dict = field(default_factory=dict)  # object key -> its placements at its goal
    # Object key -> the placer's occupied fraction at its last placement at its goal.
    goal_overlap: dict = field(default_factory=dict)
    # Keys of objects lifted even with something resting on them: what rests on them was
    # asked to come off MAX_LIFT_OFF_ASKS times already, or the image shows nothing there.
    may_disturb: set = field(default_factory=set)
    lift_off_asks: dict = field(default_factory=dict)  # (key below, key on top) -> times asked

    def history(self, key: str) -> ObjectHistory:
        return self.histories.setdefault(key, ObjectHistory())


def memory_to_json(memory: AgentMemory, **extra) -> dict:
    """`memory` (and `extra`: the agent's own counters) as a JSON-able dict."""
    return {"memory": _encode({f.name: getattr(memory, f.name) for f in fields(AgentMemory)}),
            **{k: _encode(v) for k, v in extra.items()}}


def memory_from_json(data: dict) -> tuple[AgentMemory, dict]:
    """The memory and the extras `memory_to_json` wrote. A field this version does not know is
    an error (naming it): a memory written by a newer agent cannot be taken for this one's."""
    known = {f.name for f in fields(AgentMemory)}
    stored = _decode(data["memory"])
    unknown = sorted(set(stored) - known)
    if unknown:
        raise ValueError(f"agent memory has fields this version does not know: {', '.join(unknown)}")
    return AgentMemory(**stored), {k: _decode(v) for k, v in data.items() if k != "memory"}


def _encode(value):
    if isinstance(value, ObjectHistory):
        return {"__history__": _encode(asdict(value))}
    if isinstance(value, (set, frozenset)):
        return {"__set__": sorted((_encode(v) for v in value), key=repr)}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v) for v in value]}
    if isinstance(value, list):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("__") for k in value):
            return {k: _encode(v) for k, v in value.items()}
        return {"__items__": [[_encode(k), _encode(v)] for k, v in value.items()]}
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    if hasattr(value, "item"):  # a numpy scalar
        return value.item()
    raise TypeError(f"agent memory holds a {type(value).__name__} ({value!r}), which has no JSON form")


def _decode(value):
    if isinstance(value, list):
        return [_decode(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "__history__" in value:
        return ObjectHistory(**_decode(value["__history__"]))
    if "__set__" in value:
        return {_decode(v) for v in value["__set__"]}
    if "__tuple__" in value:
        return tuple(_decode(v) for v in value["__tuple__"])
    if "__items__" in value:
        return {_decode(k): _decode(v) for k, v in value["__items__"]}
    return {k: _decode(v) for k, v in value.items()}
