# Paper Table 3: 20 objects in the initial scene, 10 of them targets (planning steps:
# no scene graph 45.22, position graph 29.29, accessibility graph 25.45).
# The paper does not say whether these scenes have swaps. Ten goal spots clear of twenty
# cluttered starting footprints do not fit our 0.45 x 0.6 m workspace, so goals are drawn
# without regard to the starting places (swap: any): swaps happen where goals fall.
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
  swap: any
  clutter: true
  selective: true
