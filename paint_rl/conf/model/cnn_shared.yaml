# The paper's CNN trunk shared by actor and critic.
defaults:
  - model_schema
  - _self_

name: cnn
shared_trunk: true
