"""from-step printing each buffer-spot search for an object over 8 cm tall, with what the search
finds with no discs to avoid and no cells to keep off, turned and unturned:
python buffer_trace.py EPISODE STEP OUT"""
import sys
from tamp_rearr import cli
from tamp_rearr.policy import agent as G
cls = G.SelectiveRearrangementAgent
orig = cls._buffer_spot
def traced(self, net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=None):
    out = orig(self, net_hm, seg, grasp, avoid=avoid, turn=turn, keep_off=keep_off)
    if seg.max_height > 0.08:
        free = orig(self, net_hm, seg, grasp, avoid=(), turn=turn, keep_off=None)
        free0 = orig(self, net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=None)
        kept0 = None if keep_off is None else orig(self, net_hm, seg, grasp, avoid=(), turn=0.0, keep_off=keep_off)
        print("  unturned: unrestricted", free0, "with keep_off", kept0, "grasp", round(grasp.x, 3), round(grasp.y, 3))
        print(f"BUFFER seg ({seg.world_xy[0]:.3f},{seg.world_xy[1]:.3f}) h={seg.max_height:.3f} turn={turn:.2f} "
              f"avoid={[tuple(round(v, 3) for v in a) for a in avoid]} keep_off={None if keep_off is None else int(keep_off.sum())} "
              f"-> {out}; unrestricted -> {free}", flush=True)
    return out
cls._buffer_spot = traced
ep, step, out = sys.argv[1:4]
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
