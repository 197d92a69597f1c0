"""from-step with each release-clearance check printed: python release_trace.py EPISODE STEP OUT"""
import sys
from tamp_rearr.motion import planning_scene as PS
from tamp_rearr import cli
orig = PS.PlanningScene.release_clearances
def traced(self, q, *a, **k):
    out = orig(self, q, *a, **k)
    print("RELEASE_CLEARANCES everything=%.4f neighbours=%.4f held=%.4f" % tuple(out), flush=True)
    return out
PS.PlanningScene.release_clearances = traced
ep, step, out = sys.argv[1:4]
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
