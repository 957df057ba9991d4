# RL only: PPO from scratch (the paper's "RL only" row of Table 2).
defaults:
  - ppo_schema
  - _self_

name: ppo
total_frames: 2000000
max_minutes: null
lr: 3.0e-4
epochs: 3
minibatch_size: 512
