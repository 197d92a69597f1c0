# The smallest complete task: a few objects, one kept off the goal (selective), and one
# goal spot covered by another object at the start (a swap).
name: quickstart
seed: 0
episodes: 1
step_budget: 20
policy: agent
output_dir: runs/quickstart
objects: {source: builtin, split: all}
episode:
  initial_objects: [3, 4]
  goal_objects: [2, 2]
  rotation: true
  swap: true
  clutter: false
  selective: true
