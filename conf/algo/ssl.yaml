# SSL only: one round of behaviour cloning + value regression on relabelled random-policy rollouts
# (the paper's "SSL only" row of Table 2). No PPO.
defaults:
  - ssl_schema
  - _self_

name: ssl
total_frames: 0
rounds: 1
ssl_episodes: 1024
