"""JAX's persistent compilation cache for the jaxlc command line.

Much of a short run is XLA compiling programs the previous run of the same config compiled
already (the environment's rollout, the sweep's chunk, BC's step). A command enables JAX's
persistent cache, so a second run loads them from disk instead. The cache is keyed by the
program, JAX version and backend, so an entry never stands for another program; what a run
computes is the same with or without it.

Where: JAX's own ``JAX_COMPILATION_CACHE_DIR`` when set; else ``JAXLC_COMPILATION_CACHE`` (a
directory, or ``off`` for none); else ``$XDG_CACHE_HOME/jaxlc/xla`` (``~/.cache/jaxlc/xla``).
Only programs that took at least a second to compile are stored (JAX's default threshold).
"""

from __future__ import annotations

import os
import sys

ENV = "JAXLC_COMPILATION_CACHE"
OFF = ("off", "0", "false", "no", "none")
MAX_BYTES = 2 * 1024**3  # least recently used entries are evicted beyond this


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxlc", "xla")


def cache_dir() -> str | None:
    """The directory the command line caches compiled programs in, or None (off)."""
    return os.environ.get("JAX_COMPILATION_CACHE_DIR") or _own_dir()


def _own_dir() -> str | None:
    """jaxlc's choice when JAX's own setting is absent: JAXLC_COMPILATION_CACHE, or the default."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() in OFF:
        return None
    return value or default_dir()


def enable() -> str | None:
    """Turn the cache on for this process and its subprocesses (before the first compile);
    returns its directory. Through JAX's environment variables, which a JAX imported later
    (a subprocess) reads, and jax.config when this process has imported JAX already."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):  # JAX's own setting: left as it is
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    path = _own_dir()
    if path is None:
        return None
    os.environ["JAX_COMPILATION_CACHE_DIR"] = path
    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(MAX_BYTES))
    if "jax" in sys.modules:  # imported already: its config read the environment then
        import jax

        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_compilation_cache_max_size", int(os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"]))
    return path
