"""The sweep sharded over several devices gives the single-device results (2 forced CPU devices)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_member_axis_sharded_over_two_devices_matches_one_device():
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "tests", "scripts", "sharded_sweep.py"),
            os.path.join(ROOT, "configs", "smoke.toml"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["devices"] == 2
    assert r["sharded_num_devices"] == 2 and r["sharded_on"] == [0, 1]  # every state leaf spans both devices
    assert r["single_num_devices"] == 1 and r["single_on"] == [0]
    # Partitioned programs may round differently (XLA fuses per device), never more than that:
    assert r["discrete_equal"], r  # actions, episodes, counters identical; frames within one grey level
    assert r["floats_close"], r


def test_members_that_do_not_divide_stay_on_one_device(capsys):
    import jax

    from jaxlc.harness.devices import member_shardings

    devices = jax.devices() * 2  # pretend two devices: the same device twice is enough for the rule
    assert member_shardings(3, devices=devices) == (None, None)
    assert "do not divide evenly" in capsys.readouterr().err
    assert member_shardings(4, enabled=False, devices=devices) == (None, None)
    assert member_shardings(4, devices=jax.devices()[:1]) == (None, None)
