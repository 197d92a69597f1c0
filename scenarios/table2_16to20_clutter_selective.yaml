# Paper Table 2: table2_16to20_clutter_selective0
name: table2_16to20_clutter_selective
seed: 0
episodes: 100
step_budget: 80
policy: agent
output_dir: runs/table2_16to20_clutter_selective
objects: {source: builtin, split: all}
episode:
  initial_objects: [16, 20]
  goal_objects: [5, 10]
  rotation: true
  swap: false
  clutter: true
  selective: true
