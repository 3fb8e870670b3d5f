"""Training: the compiled sweep program, its host loop, checkpoints, evaluation and reports."""
