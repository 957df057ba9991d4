# Expert data: clone the policy on a file of (observation, action) pairs, e.g. written by the greedy
# painter (paint_rl.envs.greedy.write_expert_dataset); then PPO for algo.total_frames (0: none).
defaults:
  - ssl_schema
  - _self_

name: bc
total_frames: 0
pairs: ???
