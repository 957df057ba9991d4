"""Layer 1, environments: the simulation, the TorchRL and Gymnasium envs, observations, reference data,
the benchmark sets and the greedy search over the env's strokes."""
