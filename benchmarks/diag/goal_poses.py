"""Goal and initial poses of a logged episode (regenerated from its scenario.json). Run with PYTHONPATH at the episode's code."""
import json, sys
from tamp_rearr.config import scenario_from_dict
from tamp_rearr.sim.episode import EpisodeGenerator
ep = sys.argv[1]
d = json.load(open(ep + "/scenario.json"))
sc = scenario_from_dict(d["scenario"])
e = EpisodeGenerator(sc).generate(d["index"])
for n, p in e.spec.goal_poses.items():
    i = e.spec.initial_poses.get(n)
    print(f"{n:22s} goal {p.as_list()}  initial {i.as_list() if i else None}")
