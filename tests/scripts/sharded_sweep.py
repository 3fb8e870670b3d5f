"""Run by tests/test_devices.py in a fresh process with 2 forced CPU devices: the smoke
sweep sharded over both devices and on one device; prints a JSON comparison."""

import json
import os
import sys

os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"

import jax
import numpy as np

from jaxlc.config import load_config
from jaxlc.harness.sweep import build_sweep


def run(config_path: str, shard: bool):
    # vanilla D3QN only (no demonstrations to generate), 2 seeds: one member per device
    overrides = [f"train.shard_members={'true' if shard else 'false'}", 'run.methods=["d3qn"]', "run.seeds=2"]
    sweep = build_sweep(load_config(config_path, overrides))
    state, _ = sweep.warmup(sweep.init())
    logs = []
    for _ in range(3):
        state, log = sweep.chunk(state)
        logs.append(log)
    devices = sorted({d.id for leaf in jax.tree.leaves(state) for d in leaf.devices()})
    return sweep.num_devices, devices, jax.tree.map(np.asarray, (state, logs))


def main():
    n_sharded, dev_sharded, a = run(sys.argv[1], True)
    n_single, dev_single, b = run(sys.argv[1], False)
    floats_close, discrete_equal, worst = True, True, 0.0
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        if np.issubdtype(x.dtype, np.floating):
            finite = np.isfinite(x) & np.isfinite(y)
            close = np.allclose(x[finite], y[finite], rtol=1e-4, atol=1e-4) and np.array_equal(finite, np.isfinite(y))
            floats_close &= bool(close)
            worst = max(worst, float(np.max(np.abs(x[finite] - y[finite]), initial=0.0)))
        elif x.dtype == np.uint8:  # rendered frames: XLA may round a pixel one grey level apart
            discrete_equal &= bool(np.max(np.abs(x.astype(int) - y.astype(int)), initial=0) <= 1)
        else:
            discrete_equal &= bool(np.array_equal(x, y))
    print(
        json.dumps(
            {
                "devices": jax.device_count(),
                "sharded_num_devices": n_sharded,
                "single_num_devices": n_single,
                "sharded_on": dev_sharded,
                "single_on": dev_single,
                "floats_close": floats_close,
                "discrete_equal": discrete_equal,
                "max_float_diff": worst,
            }
        )
    )


if __name__ == "__main__":
    main()
