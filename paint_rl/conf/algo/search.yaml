# Search-improved cloning (paint_rl.learn.search_bc): the policy proposes strokes, the env's exact
# renderer scores them (the greedy search's closed forms), the best is cloned into the actor and
# the critic regresses GAE returns; half the steps execute the searched stroke, half the policy's
# own mean. Optionally after SSL rounds (algo.ssl_first) and before PPO (algo.ppo_after frames).
defaults:
  - search_schema
  - _self_

name: search
total_frames: 2000000
ssl_first: 0
search_proposals: 16
search_uniform: 16
