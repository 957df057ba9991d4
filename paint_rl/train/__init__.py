"""Layer 3, training: Hydra config schemas, builders, collectors, the PPO phase, schemes, checkpoints, the run."""
