# Root config of train.py. Groups follow the code's seams; each group's file names its schema
# (paint_rl/train/config.py) first, so misspelt keys fail before the run.
defaults:
  - train_schema
  - env: paint
  - model: cnn
  - algo: ppo
  - collector: single
  - logger: csv
  - _self_

seed: 0
device: cpu
# torch intra-op threads. 1 by default: on a shared 2-core machine, 2 threads oversubscribe the
# cores and the CNN ran 2x (batch 512) to 40x (batch 8) slower than with 1 (docs/training.md).
threads: 1
out_dir: ${hydra:runtime.output_dir}
checkpoint_every: 10
resume: null

hydra:
  run:
    dir: outputs/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
    # job number; each job's .hydra/overrides.yaml lists its overrides (override values may be paths)
    subdir: ${hydra.job.num}
  job:
    chdir: false
