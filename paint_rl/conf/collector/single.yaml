# torchrl.collectors.Collector in the training process (the env is already batched).
defaults:
  - collector_schema
  - _self_

name: single
frames_per_batch: 2048
