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
threads: null
out_dir: ${hydra:runtime.output_dir}
checkpoint_every: 10
resume: null

hydra:
  run:
    dir: outputs/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
