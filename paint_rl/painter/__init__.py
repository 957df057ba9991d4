"""Layer 4, runtime painting: the windowed painter, its agents, closed-loop painting and image metrics."""
