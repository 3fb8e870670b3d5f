"""Checkpoints of the whole sweep state with orbax (atomic: written aside, then renamed).

A checkpoint holds every member's networks, optimiser, replay buffer, environment
states, keys and counters, plus a small JSON of host-side counters, so a resumed run
continues exactly where the saved one stood. orbax lists only finished checkpoints;
``restore_latest`` additionally reports and skips one that cannot be read (and, resuming,
moves it aside to ``<step>.damaged``, so that step can be saved again), and refuses when
none can (rather than letting a resumed run start over on top of them). The JSON meta
carries ``format_version``: a checkpoint of another format (the state's fields or the meta's
keys laid out otherwise) is refused in one line before its state is read, and nothing is
moved aside.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from jaxlc import __version__
from jaxlc.errors import other_format
from jaxlc.files import DiskFullError, is_disk_full

# The layout of a checkpoint: the state's fields (the sweep's MemberState and all it holds)
# and the meta's keys. A field added, removed or meaning something else is a new version.
FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """Checkpoints exist but none of them reads back into the state asked for, or one is of
    another format."""


class _DropDiskFullReports(logging.Filter):
    """orbax's worker threads log a full disk with their tracebacks before ``save`` raises
    it; the DiskFullError that ``save`` raises says it once."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not is_disk_full(Exception(record.getMessage())) and not (
            record.exc_info and is_disk_full(record.exc_info[1])
        )


for _name in ("absl", "asyncio"):
    logging.getLogger(_name).addFilter(_DropDiskFullReports())


def _abstract(tree):
    return jax.tree.map(ocp.utils.to_shape_dtype_struct, tree)


class Checkpoints:
    def __init__(self, directory: str | os.PathLike, keep: int = 2):
        self.directory = os.path.abspath(directory)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, step: int, state: Any, meta: dict) -> None:
        """Checkpoint ``step`` (``meta`` gains the format and jaxlc versions); a full disk is a
        DiskFullError (the older checkpoints stay intact)."""
        meta = meta | {"format_version": FORMAT_VERSION, "jaxlc_version": __version__}
        args = ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta))
        try:
            with ctrl_c_held():
                self.manager.save(step, args=args, force=True)
                self.manager.wait_until_finished()
        except Exception as err:
            if is_disk_full(err):
                raise DiskFullError(
                    f"no space left on the device to write checkpoint {step} in {self.directory}"
                ) from None
            raise

    def steps(self) -> list[int]:
        self.manager.reload()
        return sorted(self.manager.all_steps())

    def meta(self, step: int) -> dict:
        """Checkpoint ``step``'s JSON meta, its state left unread."""
        return dict(self.manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])

    def check_format(self, step: int, meta: dict) -> None:
        """A CheckpointError when ``meta`` (checkpoint ``step``'s) is of another format."""
        if meta.get("format_version") != FORMAT_VERSION:
            where = os.path.join(self.directory, str(step))
            fix = "train a new run, or use the jaxlc that wrote it"
            version, writer = meta.get("format_version"), meta.get("jaxlc_version")
            raise CheckpointError(other_format(where, "checkpoint", version, FORMAT_VERSION, __version__, fix, writer))

    def restore(self, step: int, like: Any) -> tuple[Any, dict]:
        """Checkpoint ``step`` read into the structure of ``like``, and its meta; a
        CheckpointError if it is of another format."""
        self.check_format(step, self.meta(step))
        return self._read(step, like)

    def _read(self, step: int, like: Any) -> tuple[Any, dict]:
        args = ocp.args.Composite(state=ocp.args.StandardRestore(_abstract(like)), meta=ocp.args.JsonRestore())
        out = self.manager.restore(step, args=args)
        return out["state"], dict(out["meta"])

    def restore_latest(
        self, like: Any, set_aside: bool = False, check: Callable[[dict], None] | None = None
    ) -> tuple[int, Any, dict] | None:
        """The newest checkpoint that reads back; None if there is none. With ``set_aside``,
        newer ones that cannot be read are renamed ``<step>.damaged`` (kept, not deleted).
        ``check(meta)`` sees each checkpoint's meta before its state is read, and may refuse it
        by raising. A CheckpointError when there are checkpoints but none reads back, and when
        one of another format is found (then nothing is moved)."""
        steps, failed = self.steps(), []

        def damaged(step: int, err: Exception) -> None:
            print(
                f"warning: checkpoint {step} in {self.directory} cannot be read ({type(err).__name__}: "
                f"{str(err)[:200]}); trying an older one",
                file=sys.stderr,
            )
            failed.append((step, err))

        for step in reversed(steps):
            try:
                meta = self.meta(step)
            except Exception as err:  # noqa: BLE001 - a damaged checkpoint (of many kinds): say so, try the one before
                damaged(step, err)
                continue
            self.check_format(step, meta)  # another format is refused, not skipped as damaged
            if check is not None:
                check(meta)
            try:
                state, meta = self._read(step, like)
            except Exception as err:  # noqa: BLE001 - as above
                damaged(step, err)
                continue
            if set_aside:
                for bad, _ in failed:
                    self._set_aside(bad)
            return step, state, meta
        if failed:
            step, err = failed[0]
            raise CheckpointError(
                f"none of the checkpoints {steps} in {self.directory} reads back into this run's "
                f"state (newest, {step}: {type(err).__name__}: {str(err)[:160]}); was the run's "
                "config.toml edited?"
            )
        return None

    def _set_aside(self, step: int) -> None:
        source = os.path.join(self.directory, str(step))
        target, n = f"{source}.damaged", 1
        while os.path.exists(target):
            n += 1
            target = f"{source}.damaged-{n}"
        os.rename(source, target)
        print(f"note: moved the unreadable checkpoint {step} aside to {target}", file=sys.stderr)
        self.manager.reload()

    def close(self) -> None:
        self.manager.close()


@contextlib.contextmanager
def ctrl_c_held():
    """A Ctrl-C (SIGINT) inside the block is held, then raised as KeyboardInterrupt once the
    block has finished. orbax's save runs thread pools and asyncio, which an interrupt in their
    midst can turn into another error, or lose; held, it lands after a complete checkpoint.
    Only in the main thread, and only while Python's own handler is installed."""
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    held = []
    signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if held:
        raise KeyboardInterrupt


def save_params(directory: str | os.PathLike, params: Any) -> None:
    """A standalone parameter tree (e.g. the BC networks), atomically, as host arrays (so
    that every process of a multi-process run can save the copy it holds)."""
    path = os.path.abspath(directory)
    try:
        with ocp.StandardCheckpointer() as ckpt:
            ckpt.save(path, jax.tree.map(np.asarray, params), force=True)
    except Exception as err:
        if is_disk_full(err):
            raise DiskFullError(f"no space left on the device to write {path}") from None
        raise


def load_params(directory: str | os.PathLike, like: Any) -> Any:
    with ocp.StandardCheckpointer() as ckpt:
        return ckpt.restore(os.path.abspath(directory), _abstract(like))
