"""Layer 5, reports: the paper's Table 2 (training schemes) and Table 3 (runtime painting)."""
