# Combined (the paper's Algorithm 1 + PPO): rounds of roll out, relabel, clone + value, then PPO on
# the real targets starting from the cloned policy; round 0 rolls out the random policy.
defaults:
  - ssl_schema
  - _self_

name: ppo_ssl
total_frames: 2000000
rounds: 4
ssl_episodes: 1024
