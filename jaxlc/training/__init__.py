"""Training: the compiled sweep program, its host loop, checkpoints, the run directory and
the run pipeline (demos, BC, the D3QN sweep, evaluation, the run's report)."""
