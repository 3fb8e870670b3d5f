"""How much device memory and disk a sweep needs, known from shapes alone (nothing is allocated).

``check_fits`` runs before anything is compiled: a config whose training state cannot
fit the device is refused with the figures and what to lower, instead of failing deep
inside XLA (or swapping a CPU machine to a halt). ``check_disk`` runs before the run
directory is created: no room for the first checkpoint is refused the same way.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc import replay
from jaxlc.config import DEMO_METHODS
from jaxlc.files import free_bytes
from jaxlc.harness.sweep import init_members, make_program

GiB = 2**30


def tree_bytes(tree) -> int:
    return int(sum(np.prod(x.shape, dtype=np.int64) * x.dtype.itemsize for x in jax.tree.leaves(tree)))


def config_state_bytes(cfg, num_arms: int | None = None) -> dict:
    """Bytes of the stacked D3QN training state that ``cfg`` would create (with
    ``num_arms`` ablation arms of d3qn_demo instead of its methods, if given), and of its
    demonstrations (estimated from demos.episodes at 120 decisions each, an upper bound)."""
    program = make_program(cfg)
    members = (len(cfg.rl_methods) if num_arms is None else num_arms) * len(cfg.seeds)
    if members == 0:
        return {"state": 0, "replay": 0, "demos": 0, "members": 0}
    no_demos = replay.demo_store_from(None, program.replay)
    keys = jax.ShapeDtypeStruct((members, 2), jnp.uint32)
    shapes = jax.eval_shape(lambda k: init_members(k, cfg.env_params(), no_demos, program), keys)
    h, w, _ = program.env.observation_shape
    demos = cfg.demos.episodes * 121 * h * w if num_arms or set(DEMO_METHODS) & set(cfg.rl_methods) else 0
    return {
        "state": tree_bytes(shapes) + demos,
        "replay": tree_bytes(shapes.buffer),
        "demos": demos,
        "members": members,
    }


def device_memory_bytes(device=None) -> tuple[int, str]:
    """(bytes, where the figure comes from) of the device's memory: the allocator's limit
    on accelerators, the machine's available RAM on CPU."""
    device = jax.devices()[0] if device is None else device
    stats = None
    try:
        stats = device.memory_stats()
    except Exception:  # noqa: BLE001 - not every backend implements memory_stats
        stats = None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"]), f"{device.device_kind} allocator limit"
    available = _mem_available()
    if available:
        return available, "available RAM"
    return 0, "unknown"


def _mem_available() -> int:
    """MemAvailable (free + reclaimable page cache) on Linux; else the free pages."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:  # MemFree only: an underestimate where the page cache is large
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 0


def check_fits(cfg, headroom: float = 1.5, limit_bytes: int | None = None, num_arms: int | None = None) -> dict:
    """Raise MemoryError (with the figures) if ``headroom`` x the training state ``cfg``
    would create (donated, so updated in place; the factor covers temporaries and the
    host-side copy made at checkpoints) exceeds the device memory. Nothing is allocated
    or compiled. Returns the figures otherwise."""
    need = config_state_bytes(cfg, num_arms)
    have, source = (limit_bytes, "given limit") if limit_bytes is not None else device_memory_bytes()
    figures = need | {"device": have, "device_source": source}
    if have and headroom * need["state"] > have:
        raise MemoryError(
            f"the training state of this sweep needs {need['state'] / GiB:.2f} GiB ({need['replay'] / GiB:.2f} GiB "
            f"of it replay: {need['members']} members x replay.capacity {cfg.replay.capacity:,} transitions), "
            f"{headroom:g}x that with temporaries, but the device has {have / GiB:.2f} GiB ({source}); lower "
            f"replay.capacity, run.seeds, run.methods or train.num_envs"
        )
    return figures


def _size(n: float) -> str:
    return f"{n / GiB:.1f} GiB" if n >= GiB else f"{n / 2**20:.1f} MiB"


def check_disk(cfg, run_dir: str, num_arms: int | None = None, free: int | None = None) -> str | None:
    """Refuse (MemoryError) when the disk of ``run_dir`` has no room for the first
    checkpoint (the state without its replay buffer, which starts empty); return a warning
    when it may not hold ``train.keep_checkpoints`` + 1 full ones (their uncompressed size,
    an upper bound: orbax compresses), else None. ``free``: bytes, instead of measuring."""
    need = config_state_bytes(cfg, num_arms)
    if need["members"] == 0:
        return None
    free = free_bytes(run_dir) if free is None else free
    first, full = need["state"] - need["replay"], need["state"]
    if free < first:
        raise MemoryError(
            f"{os.path.abspath(run_dir)}: {_size(free)} free on its disk, but the first checkpoint needs about "
            f"{_size(first)} (and later ones up to {_size(full)} each); free some space or choose another --out"
        )
    kept = cfg.train.keep_checkpoints + 1  # the newest is written before the oldest is deleted
    if free < kept * full:
        return (
            f"note: {_size(free)} free for {run_dir}; its {kept} checkpoints may take up to {_size(kept * full)} "
            "(uncompressed). If the disk fills, the run stops with its last checkpoint intact, to be continued "
            "with --resume"
        )
    return None
