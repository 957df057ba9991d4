# TorchRL's MultiSyncCollector: num_workers processes, each stepping its own env of env.num_envs
# canvases; frames_per_batch is the total of one iteration (a multiple of num_workers x env.num_envs).
defaults:
  - collector_schema
  - _self_

name: multiprocess
frames_per_batch: 2048
num_workers: 2
