# The paper's observation layout: the four 41 x 41 views tiled into one 82 x 82 x 3 image.
defaults:
  - env_schema
  - _self_

name: paint
num_envs: 128
layout: tiled
start: blank
critic_condition: true
