# The spatial mixture actor (paint_rl/learn/spatial.py): one Gaussian stroke per cell of the trunk's
# first feature map (9 x 9 cells around the brush), a logit per cell; the paper's CNN critic.
defaults:
  - model_schema
  - _self_

name: spatial
channels: 64
hidden: 512
shared_trunk: false
