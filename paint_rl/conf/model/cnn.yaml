# The paper's CNN trunk (64 x 8x8/4, 64 x 4x4/2, 64 x 3x3/1, FC 512), separate for actor and critic.
defaults:
  - model_schema
  - _self_

name: cnn
channels: 64
hidden: 512
shared_trunk: false
