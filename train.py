"""Train a painting agent: ``python train.py algo=ppo`` (Hydra; see conf/ and paint_rl/train/)."""

import hydra
from omegaconf import DictConfig

from paint_rl.train.config import register_configs
from paint_rl.train.run import run

register_configs()


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    metrics = run(cfg)
    # Returned for Hydra sweepers that optimise a value.
    return metrics.get("eval/benchmark2/score")


if __name__ == "__main__":
    main()
