"""from-step with the placement nudge's contacts printed: python nudge_trace.py EPISODE STEP OUT"""
import sys
import numpy as np
from tamp_rearr.motion import planning_scene as PS, primitives as P
from tamp_rearr import cli
o = PS.PlanningScene.nearest_held_contact
def t(self, q, within):
    r = o(self, q, within)
    print("NEAREST_HELD_CONTACT", None if r is None else (round(r[0], 5), np.round(r[1], 3).tolist()), flush=True)
    return r
PS.PlanningScene.nearest_held_contact = t
on = P.PandaPrimitives._nudged
def n(self, scene, x, y, z, yaw, grip, slack, out):
    r = on(self, scene, x, y, z, yaw, grip, slack, out)
    print("NUDGED from", round(x, 4), round(y, 4), "to", np.round(r, 4).tolist(), flush=True)
    return r
P.PandaPrimitives._nudged = n
ep, step, out = sys.argv[1:4]
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
