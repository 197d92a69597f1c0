"""Segments and heuristic grasp filters at a logged step: python seg_at.py EPISODE STEP X Y"""
import json, sys
import numpy as np
from tamp_rearr.config import scenario_from_dict
from tamp_rearr.eval.runner import read_step_log
from tamp_rearr.sim.env import SimEnv
from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
from tamp_rearr.perception.segmentation import make_segmenter
from tamp_rearr.policy import heuristic_actions as H
ep, step, X, Y = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
info = json.load(open(ep + "/scenario.json"))
sc = scenario_from_dict(info["scenario"])
steps = read_step_log(__import__("pathlib").Path(ep))
env = SimEnv(sc)
obs = env.restore(info["index"], steps[:step])
grid = HeightmapGrid.for_world(sc.world)
hm = make_heightmap(obs, grid)
segs = make_segmenter(sc.perception.segmentation).segment(hm)
print("grid", grid.shape, grid.resolution, "observed", None if hm.observed is None else hm.observed.mean())
best = min(segs, key=lambda s: np.hypot(s.world_xy[0] - X, s.world_xy[1] - Y))
rows, cols = np.nonzero(best.mask)
print("segment", best.index, best.world_xy, "area", best.mask.sum(), "rows", rows.min(), rows.max(), "cols", cols.min(), cols.max(),
      "seen", H._observed(hm, best.mask).sum(), "h", best.max_height)
x, y = grid.to_world(rows, cols); print("world x", x.min(), x.max(), "y", y.min(), y.max())
top, (cx, cy), pts, angle, smin, smaj, hollow, z = H._grasp_frame(hm, best)
print("frame", cx, cy, angle, smin, smaj, hollow, z)
seen = H._observed(hm, best.mask); others = H._others(hm, best.mask)
for t in np.radians(np.arange(0, 180, 15)):
    p = H.pads_reach(hm, best.mask, H.Proposal("GRASP", cx, cy, z, float(angle + t), "t"))
    print(f"yaw+{np.degrees(t):.0f}: fingers_land={H.fingers_land_on(hm, best.mask, p)} span_seen={H._closing_span_is_seen(hm, seen, p.theta)} "
          f"closes_on_another={H.closes_on_another(hm, others, p)}")
print("proposals", [(p.why, round(p.x,3), round(p.y,3)) for p in H.grasp_proposals(hm, best)])
for s in segs:
    d = np.hypot(s.world_xy[0] - X, s.world_xy[1] - Y)
    if d < 0.15:
        r, c = np.nonzero(s.mask); xx, yy = grid.to_world(r, c)
        print("near seg", s.index, np.round(s.world_xy, 3), "d", round(d, 3), "area", s.mask.sum(), "h", round(s.max_height, 3),
              "x", round(xx.min(), 3), round(xx.max(), 3), "y", round(yy.min(), 3), round(yy.max(), 3))
obj = {k: v[:3] for k, v in steps[step - 1]["state"]["world"]["objects"].items()}
print("truth near:", {k: np.round(v, 3).tolist() for k, v in obj.items() if np.hypot(v[0] - X, v[1] - Y) < 0.15})
