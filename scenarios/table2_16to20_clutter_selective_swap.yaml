# Paper Table 2: table2_16to20_clutter_selective_swap0
name: table2_16to20_clutter_selective_swap
seed: 0
episodes: 100
step_budget: 90
policy: agent
output_dir: runs/table2_16to20_clutter_selective_swap
objects: {source: builtin, split: all}
episode:
  initial_objects: [16, 20]
  goal_objects: [5, 10]
  rotation: true
  swap: true
  clutter: true
  selective: true
