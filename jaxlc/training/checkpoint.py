"""Checkpoints of the whole sweep state with orbax (atomic: written aside, then renamed).

A checkpoint holds every member's networks, optimiser, replay buffer, environment
states, keys and counters, plus a small JSON of host-side counters, so a resumed run
continues exactly where the saved one stood. orbax lists only finished checkpoints;
``restore_latest`` additionally reports and skips one that cannot be read (and, resuming,
moves it aside to ``<step>.damaged``, so that step can be saved again), and refuses when
none can (rather than letting a resumed run start over on top of them). A checkpoint
written before a state field existed (``ADDED_FIELDS``: a replay-buffer field, or a
vehicle field) is restored with that field left out, which is then filled in: the
buffer's from the fresh state passed as ``like``, the vehicles' derived from what the
checkpoint holds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import signal
import sys
import threading
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from jaxlc.files import DiskFullError, is_disk_full
from jaxlc.replay import ReplayState
from jaxlc.sim.state import VehicleState

# MemberState fields newer than some checkpoints: {dotted part: (fields, fill)}, where
# fill(the part as restored, a dict of the fields it holds; the restored state; like) gives
# the whole part. The buffer's teacher_action comes from ``like`` (-1, no teacher labels);
# the vehicles' ``long`` from their lengths, as the code before the field told a long
# vehicle (longer than its episode's cars).
ADDED_FIELDS = {
    "buffer": (("teacher_action",), lambda old, state, like: like.buffer.replace(**old)),
    "env_state.vehicles": (
        ("long",),
        lambda old, state, like: VehicleState(
            **old, long=old["length"] > state.env_state.scenario.vehicle_length[..., None]
        ),
    ),
}


class CheckpointError(RuntimeError):
    """Checkpoints exist but none of them reads back into the state asked for."""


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
        """Checkpoint ``step``; a full disk is a DiskFullError (the older checkpoints stay intact)."""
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

    def _restore(self, step: int, like: Any) -> tuple[Any, dict]:
        args = ocp.args.Composite(state=ocp.args.StandardRestore(_abstract(like)), meta=ocp.args.JsonRestore())
        out = self.manager.restore(step, args=args)
        return out["state"], dict(out["meta"])

    def restore(self, step: int, like: Any) -> tuple[Any, dict]:
        try:
            return self._restore(step, like)
        except Exception as err:
            for parts in _older_layouts(like):  # the checkpoint may predate some of ADDED_FIELDS
                try:
                    state, meta = self._restore(step, _without(like, parts))
                except Exception:  # noqa: BLE001, S112 (orbax raises many kinds; the first is reported)
                    continue
                fields = [f"{part}.{name}" for part in parts for name in ADDED_FIELDS[part][0]]
                print(
                    f"note: checkpoint {step} in {self.directory} predates the state fields {', '.join(fields)}; "
                    "filled in",
                    file=sys.stderr,
                )
                return _filled(state, like, parts), meta
            raise err from None

    def restore_latest(self, like: Any, set_aside: bool = False) -> tuple[int, Any, dict] | None:
        """The newest checkpoint that reads back; None if there is none. With ``set_aside``,
        newer ones that cannot be read are renamed ``<step>.damaged`` (kept, not deleted).
        A CheckpointError when there are checkpoints but none reads back."""
        steps, failed = self.steps(), []
        for step in reversed(steps):
            try:
                state, meta = self.restore(step, like)
            except Exception as err:  # noqa: BLE001 - a damaged checkpoint (of many kinds): say so, try the one before
                print(
                    f"warning: checkpoint {step} in {self.directory} cannot be read ({type(err).__name__}: "
                    f"{str(err)[:200]}); trying an older one",
                    file=sys.stderr,
                )
                failed.append((step, err))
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


def _older_layouts(like: Any) -> list[tuple[str, ...]]:
    """Every non-empty set of ``ADDED_FIELDS`` parts that ``like`` (a MemberState) has."""
    if not isinstance(getattr(like, "buffer", None), ReplayState):
        return []
    parts = tuple(ADDED_FIELDS)
    return [tuple(p for i, p in enumerate(parts) if mask >> i & 1) for mask in range(1, 2 ** len(parts))]


def _fields(node: Any, leave_out: tuple[str, ...]) -> dict:
    return {
        f.name: getattr(node, f.name)
        for f in dataclasses.fields(node)
        if f.metadata.get("pytree_node", True) and f.name not in leave_out
    }


def _get(tree: Any, part: str) -> Any:
    for name in part.split("."):
        tree = getattr(tree, name)
    return tree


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


def _replaced(tree: Any, part: str, value: Any) -> Any:
    """``tree`` with its dotted ``part`` replaced by ``value``."""
    head, _, rest = part.partition(".")
    return tree.replace(**{head: _replaced(getattr(tree, head), rest, value) if rest else value})


def _without(like: Any, parts: tuple[str, ...]) -> Any:
    """``like`` with each of ``parts`` as a dict of its fields less the added ones."""
    for part in parts:
        like = _replaced(like, part, _fields(_get(like, part), ADDED_FIELDS[part][0]))
    return like


def _filled(state: Any, like: Any, parts: tuple[str, ...]) -> Any:
    """A state restored with ``_without(like, parts)``, its added fields filled in."""
    for part in parts:
        state = _replaced(state, part, ADDED_FIELDS[part][1](_get(state, part), state, like))
    return state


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
