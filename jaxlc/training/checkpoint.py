"""Checkpoints of the whole sweep state with orbax (atomic: written aside, then renamed).

A checkpoint holds every member's networks, optimiser, replay buffer, environment
states, keys and counters, plus a small JSON of host-side counters, so a resumed run
continues exactly where the saved one stood. orbax lists only finished checkpoints;
``restore_latest`` additionally reports and skips one that cannot be read.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp


def _abstract(tree):
    return jax.tree.map(ocp.utils.to_shape_dtype_struct, tree)


class Checkpoints:
    def __init__(self, directory: str | os.PathLike, keep: int = 2):
        self.directory = os.path.abspath(directory)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, step: int, state: Any, meta: dict) -> None:
        args = ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta))
        self.manager.save(step, args=args, force=True)
        self.manager.wait_until_finished()

    def steps(self) -> list[int]:
        self.manager.reload()
        return sorted(self.manager.all_steps())

    def restore(self, step: int, like: Any) -> tuple[Any, dict]:
        args = ocp.args.Composite(state=ocp.args.StandardRestore(_abstract(like)), meta=ocp.args.JsonRestore())
        out = self.manager.restore(step, args=args)
        return out["state"], dict(out["meta"])

    def restore_latest(self, like: Any) -> tuple[int, Any, dict] | None:
        """The newest checkpoint that reads back; None if there is none."""
        for step in reversed(self.steps()):
            try:
                state, meta = self.restore(step, like)
                return step, state, meta
            except Exception as err:  # a damaged checkpoint: say so, try the one before
                print(f"warning: checkpoint {step} in {self.directory} cannot be read ({type(err).__name__}: "
                      f"{str(err)[:200]}); trying an older one", file=sys.stderr)  # fmt: skip
        return None

    def close(self) -> None:
        self.manager.close()


def save_params(directory: str | os.PathLike, params: Any) -> None:
    """A standalone parameter tree (e.g. the BC networks), atomically, as host arrays (so
    that every process of a multi-process run can save the copy it holds)."""
    path = os.path.abspath(directory)
    with ocp.StandardCheckpointer() as ckpt:
        ckpt.save(path, jax.tree.map(np.asarray, params), force=True)


def load_params(directory: str | os.PathLike, like: Any) -> Any:
    with ocp.StandardCheckpointer() as ckpt:
        return ckpt.restore(os.path.abspath(directory), _abstract(like))
