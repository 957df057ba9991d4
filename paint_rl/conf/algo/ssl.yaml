# SSL only: behaviour cloning + value regression on relabelled random-policy rollouts (the paper's
# "SSL only" row of Table 2). No PPO. Each round clones on ssl_episodes fresh random episodes, the
# actor carrying over; the paper's row is one round (algo.rounds=1). With algo.max_minutes the
# rounds stop when the budget is spent, so SSL only can be given the other schemes' wall clock.
defaults:
  - ssl_schema
  - _self_

name: ssl
total_frames: 0
rounds: 64
ssl_episodes: 1024
ssl_epochs: 3  # each round brings fresh data: a few passes (10 passes of the same data per round drifted)
eval_every_rounds: 4
