# Paper Table 2: table2_3to7_selective_swap0
name: table2_3to7_selective_swap
seed: 0
episodes: 100
step_budget: 40
policy: agent
output_dir: runs/table2_3to7_selective_swap
objects: {source: builtin, split: all}
episode:
  initial_objects: [3, 7]
  goal_objects: [1, 5]
  rotation: true
  swap: true
  clutter: false
  selective: true
