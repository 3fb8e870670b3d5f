"""The errors a run raises that the CLI maps to an exit status: RunError (a bad input, exit
2) and NonFiniteError (exit 3). Here, with no imports, so that every layer (training, the
analyses) can raise them and the CLI can catch them without loading JAX's modules."""

from __future__ import annotations


class RunError(RuntimeError):
    """A run directory that cannot be used as asked (exists, holds another config...)."""


class NonFiniteError(RuntimeError):
    """The loss became NaN or Inf; the last good checkpoint is kept."""
