# Paper Table 3: 20 objects in the initial scene, 10 of them targets (planning steps:
# no scene graph 45.22, position graph 29.29, accessibility graph 25.45).
name: table3_20objects
seed: 0
episodes: 100
step_budget: 100
policy: agent
output_dir: runs/table3_20objects
objects: {source: builtin, split: all}
episode:
  initial_objects: [20, 20]
  goal_objects: [10, 10]
  rotation: true
  swap: false
  clutter: true
  selective: true
