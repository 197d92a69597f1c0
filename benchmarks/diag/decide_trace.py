"""from-step with the action selector's answers printed: python decide_trace.py EPISODE STEP OUT"""
import sys
from tamp_rearr.policy import action_selection as A
from tamp_rearr import cli
orig = A.HeuristicActions.decide
def traced(self, hm, net_hm, seg, history, force=None, protected=None):
    out = orig(self, hm, net_hm, seg, history, force=force, protected=protected)
    a, why = out
    print(f"DECIDE seg at ({seg.world_xy[0]:.3f},{seg.world_xy[1]:.3f}) area={seg.area:.4f} h={seg.max_height:.3f} "
          f"force={force} grasp_fail={history.grasp_failures} plan_fail={history.plan_failures} "
          f"failed_grasps={len(history.failed_grasps)} -> {None if a is None else (a.kind, round(a.x,3), round(a.y,3))} {why}", flush=True)
    return out
A.HeuristicActions.decide = traced
from tamp_rearr.policy import agent as G
cls = next(c for c in vars(G).values() if isinstance(c, type) and hasattr(c, "_ask_for_room"))
o_ask = cls._ask_for_room
def ask(self, key, seg, segments, keys, memory, named=()):
    r = o_ask(self, key, seg, segments, keys, memory, named)
    print("ASK_FOR_ROOM", key, "named", named, "->", r, "rounds", memory.blocked_rounds.get(key), "make_room", dict(memory.make_room), flush=True)
    return r
cls._ask_for_room = ask
o_nb = cls._neighbour_in_the_way
def nb(self, key, mask, height, own, segments, keys, memory, near=0.0):
    r = o_nb(self, key, mask, height, own, segments, keys, memory, near)
    print("NEIGHBOUR_IN_THE_WAY", key, "->", r, keys.get(r), "may:", {keys.get(i): self._may_make_room(keys.get(i), key, memory) for i in segments if i != own}, flush=True)
    return r
cls._neighbour_in_the_way = nb
ep, step, out = sys.argv[1:4]
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
