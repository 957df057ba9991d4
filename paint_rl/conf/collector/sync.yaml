# Old name of collector=single, kept so that existing command lines still work.
defaults:
  - single
  - _self_
