"""The host side of training: the config turned into the compiled core's inputs (``sweep``),
the loops around it (``sweep_loop``, ``bc_fit``), the run directory, checkpoints, logs, the
whole experiment (``experiment``), evaluation outputs, the report and exported policies."""
