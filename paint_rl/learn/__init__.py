"""Layer 2, learning: the networks, goal relabelling, trajectory rollouts, cloning losses and the
self-supervised rounds."""
