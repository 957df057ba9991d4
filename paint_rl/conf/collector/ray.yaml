# TorchRL's RayCollector: num_workers Ray actors, each with its own env of env.num_envs canvases.
# address: null starts a local Ray instance with num_cpus CPUs (null: all); "auto" joins the cluster
# this machine belongs to (after `ray start`); "ray://HEAD:10001" connects through Ray Client.
defaults:
  - collector_schema
  - _self_

name: ray
frames_per_batch: 2048
num_workers: 2
address: null
num_cpus: null
cpus_per_worker: 1.0
gpus_per_worker: 0.0
