"""Placing a sweep's members across the local devices (one program, no per-device loop).

Every array of the stacked training state has the member axis first, and members never
talk to each other, so sharding that axis over a 1-D mesh of all devices lets XLA run
each device's members on it with no communication. Shared inputs (environment
parameters, demonstrations) are replicated. With one device, or a member count the
device count does not divide, everything stays on the default device (several
processes: an error, as no process can hold another's members).
"""

from __future__ import annotations

import sys

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def member_shardings(num_members: int, enabled: bool = True, devices=None):
    """(sharding of the member axis, replicated sharding), or (None, None) if not sharded."""
    devices = jax.devices() if devices is None else devices
    if (not enabled and jax.process_count() == 1) or len(devices) == 1:
        return None, None
    if num_members % len(devices):
        if jax.process_count() > 1:  # one process cannot hold another's members
            raise ValueError(
                f"{num_members} sweep members do not divide evenly over the {len(devices)} devices "
                f"of {jax.process_count()} processes; choose seeds x methods as a multiple of "
                "the device count"
            )
        print(
            f"warning: {num_members} sweep members do not divide evenly over {len(devices)} devices; "
            f"running them all on {devices[0]} (choose seeds x methods as a multiple of the device count)",
            file=sys.stderr,
        )
        return None, None
    mesh = Mesh(np.array(devices), ("members",))
    return NamedSharding(mesh, PartitionSpec("members")), NamedSharding(mesh, PartitionSpec())
