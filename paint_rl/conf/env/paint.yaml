# The paper's painting env on 41 x 41 patches of the built-in training images, stacked observations.
defaults:
  - env_schema
  - _self_

name: paint
num_envs: 128
layout: stacked
start: blank
critic_condition: true
max_steps: 50
t_min: 5
