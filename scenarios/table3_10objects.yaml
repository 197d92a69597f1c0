# Paper Table 3: 10 objects in the initial scene, all 10 of them targets (planning steps:
# no scene graph 35.13, position graph 19.94, accessibility graph 15.61). The scene-graph
# type is chosen with the agent's sequencing settings (perception issue).
name: table3_10objects
seed: 0
episodes: 100
step_budget: 80
policy: agent
output_dir: runs/table3_10objects
objects: {source: builtin, split: all}
episode:
  initial_objects: [10, 10]
  goal_objects: [10, 10]
  rotation: true
  swap: false
  clutter: true
  selective: false
