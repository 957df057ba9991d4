# The spatial mixture actor built around the paper's Gaussian head (paint_rl/learn/spatial.py,
# prior=True): warm-started from a Gaussian actor's checkpoint (algo.init=...), it begins as that
# actor's deterministic policy and learns per-cell modes on top of it.
defaults:
  - model_schema
  - _self_

name: spatial
channels: 64
hidden: 512
shared_trunk: false
prior: true
