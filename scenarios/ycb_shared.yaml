# The six scanned YCB objects from ../shared/assets (an object folder instead of the
# built-in library).
name: ycb_shared
seed: 0
episodes: 2
step_budget: 20
policy: agent
output_dir: runs/ycb_shared
objects: {source: folder, folder: ../../shared/assets/drake_models/ycb}
episode:
  initial_objects: [3, 4]
  goal_objects: [3, 4]
  rotation: true
  swap: false
  clutter: false
  selective: false
