"""Training across several processes (hosts) with ``jax.distributed``: one program.

    jaxlc train --out /shared/runs/big --coordinator host0:1234 --num-processes 2 --process-id 0
    jaxlc train --out /shared/runs/big --coordinator host0:1234 --num-processes 2 --process-id 1

Every process runs the same host loop. The member axis is sharded over the devices of
all processes (``jax.devices()`` is global after ``initialize``), so each process
trains its share of the members and the compiled program needs no communication
(members are independent). What the host loop reads (episode logs, counters, final
parameters) is gathered to every process with ``process_allgather``; orbax writes each
process's shards of a checkpoint; everything else in the run directory (config, demos,
CSV, evaluation, report) is written by process 0 alone. The run directory must be on a
file system every process sees. Everything small that does not depend on the members
(demonstrations, BC, the reference policies) is computed by every process alike, which
keeps them in step without messages.
"""

from __future__ import annotations

import jax
import numpy as np


def initialize(coordinator: str, num_processes: int, process_id: int) -> None:
    """Join the job; call before anything else touches JAX. On CPU the processes talk
    through gloo (GPUs use their own collectives)."""
    if num_processes < 1 or not 0 <= process_id < num_processes:
        raise ValueError(f"--process-id must be in [0, {num_processes}), got {process_id}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)


def count() -> int:
    return jax.process_count()


def is_primary() -> bool:
    """Process 0 writes the run directory's files (and shows the progress bar)."""
    return jax.process_index() == 0


def say(msg: str) -> None:
    """Print on process 0 only (every process runs the same host loop)."""
    if is_primary():
        print(msg, flush=True)


def to_host(tree):
    """Numpy copies of a pytree of (possibly sharded across processes) arrays, whole on
    every process."""
    if count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))


def agree(ok: bool) -> bool:
    """Process 0's ``ok`` on every process (e.g. whether it could open the run directory):
    the others stop with it instead of waiting for it forever."""
    if count() == 1:
        return ok
    from jax.experimental import multihost_utils

    return bool(multihost_utils.broadcast_one_to_all(np.int32(ok)))
