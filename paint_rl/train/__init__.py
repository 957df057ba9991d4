"""Training: Hydra config schemas, builders, the PPO phase, checkpoints and the run loop."""
