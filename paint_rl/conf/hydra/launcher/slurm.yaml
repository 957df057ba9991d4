# Sweeps on a SLURM cluster through the submitit launcher (pip install 'paint_rl[launchers]'):
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu seed=0,1,2
# Each run of the sweep becomes one SLURM job; the fields are hydra-submitit-launcher's.
defaults:
  - submitit_slurm

partition: ???          # your cluster's partition: must be given
timeout_min: 240        # wall-clock limit of each job
nodes: 1
tasks_per_node: 1
cpus_per_task: 8        # env stepping and collector workers run on these
gpus_per_node: 0        # 1 with device=cuda
mem_gb: 16
array_parallelism: 16   # jobs of the sweep running at once
name: paint_rl_${hydra.job.name}
