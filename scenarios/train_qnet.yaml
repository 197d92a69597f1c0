# Q-network training scenes (tamp-rearr train qnet): clutter of the training objects only,
# so the benchmark's unseen (test split) objects stay unseen. The goal settings are needed
# by the episode generator but the trainer ignores the goal.
name: train_qnet
seed: 7
episodes: 100000
step_budget: 30
policy: agent
output_dir: runs/qnet
objects: {source: builtin, split: train}
episode:
  initial_objects: [6, 14]
  goal_objects: [1, 1]
  rotation: true
  swap: false
  clutter: true
  selective: true
