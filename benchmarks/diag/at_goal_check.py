"""How far a segment lies from the goal image's segment at its goal, by centroid and by
outline middle, at a logged step: python at_goal_check.py EPISODE STEP X Y
(X, Y: a point on the object now; the goal segment taken is the one the matching gives it)."""
import json
import sys
from pathlib import Path

import numpy as np

from tamp_rearr.config import scenario_from_dict
from tamp_rearr.eval.runner import read_step_log
from tamp_rearr.perception.heightmap import HeightmapGrid, make_heightmap
from tamp_rearr.perception.matching import match_to_goal
from tamp_rearr.perception.segmentation import make_segmenter, outline_centre
from tamp_rearr.sim.env import SimEnv

ep, step, X, Y = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
info = json.load(open(ep + "/scenario.json"))
sc = scenario_from_dict(info["scenario"])
env = SimEnv(sc)
obs = env.restore(info["index"], read_step_log(Path(ep))[:step])
grid = HeightmapGrid.for_world(sc.world)
segmenter = make_segmenter(sc.perception.segmentation)
segs = segmenter.segment(make_heightmap(obs, grid))
goals = segmenter.segment(make_heightmap(env.goal_observation(), grid))
goal_of = match_to_goal(segs, goals).goal_of
seg = min(segs, key=lambda s: np.hypot(s.world_xy[0] - X, s.world_xy[1] - Y))
goal = next((g for g in goals if g.index == goal_of.get(seg.index)), None)
print("segment", seg.index, "matched to goal segment", None if goal is None else goal.index)
if goal is not None:
    print(f"centroids {np.round(seg.world_xy, 3)} / {np.round(goal.world_xy, 3)}: "
          f"{100 * np.hypot(*np.subtract(seg.world_xy, goal.world_xy)):.1f} cm apart")
    a, b = outline_centre(seg, grid), outline_centre(goal, grid)
    print(f"outline middles {np.round(a, 3)} / {np.round(b, 3)}: {100 * np.hypot(*(a - b)):.1f} cm apart; "
          f"major axes {np.degrees(seg.angle):.0f} / {np.degrees(goal.angle):.0f} deg")
