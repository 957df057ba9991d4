"""Train a painting agent: ``python train.py algo=ppo_ssl`` (the same Hydra app as ``paint-rl train``).

Configs: ``paint_rl/conf``; the app: :mod:`paint_rl.cli.train`; the run: :func:`paint_rl.train.run.run`.
"""

from paint_rl.cli.train import hydra_main

if __name__ == "__main__":
    hydra_main()
