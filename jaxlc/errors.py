"""The errors a run raises that the CLI maps to an exit status: RunError (a bad input, exit
2) and NonFiniteError (exit 3), and the one line that refuses a file of another format
version. Here, with no imports, so that every layer (training, the analyses) can raise them
and the CLI can catch them without loading JAX's modules."""

from __future__ import annotations


class RunError(RuntimeError):
    """A run directory that cannot be used as asked (exists, holds another config...)."""


class NonFiniteError(RuntimeError):
    """The loss became NaN or Inf; the last good checkpoint is kept."""


def other_format(path: str, kind: str, found, reads: int, jaxlc_version: str, fix: str, writer=None) -> str:
    """The message refusing a file that jaxlc writes but whose format version ``found`` (None:
    the file carries none) is not the one this jaxlc reads: the file, both versions (and the
    jaxlc that wrote it where the file says), and what to do. jaxlc reads one format of each
    kind of file; it converts none."""
    by = f" (written by jaxlc {writer})" if writer else ""
    return (
        f"{path}: {kind} format {'none' if found is None else found}{by}; this jaxlc ({jaxlc_version}) "
        f"reads format {reads}: {fix}"
    )
