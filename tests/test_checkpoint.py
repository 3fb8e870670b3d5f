import json
import os
import signal
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc.harness.checkpoint import FORMAT_VERSION, CheckpointError, Checkpoints, ctrl_c_held


@pytest.fixture
def python_sigint():
    """Python's own Ctrl-C handler for the test (a test worker may run with another)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_during_a_checkpoint_save_lands_after_the_checkpoint_is_complete(tmp_path, python_sigint):
    ckpts = Checkpoints(tmp_path / "ckpt")
    save = ckpts.manager.save

    def interrupted_save(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C in the midst of orbax's save
        return save(*args, **kwargs)

    ckpts.manager.save = interrupted_save
    with pytest.raises(KeyboardInterrupt):
        ckpts.save(1, {"w": jnp.arange(4.0)}, {"chunk": 1})
    assert ckpts.steps() == [1]  # written whole, and listed
    state, meta = ckpts.restore(1, {"w": jnp.zeros(4)})
    np.testing.assert_array_equal(state["w"], np.arange(4.0))
    assert meta["chunk"] == 1 and meta["format_version"] == FORMAT_VERSION
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # Ctrl-C works again


def test_ctrl_c_held_raises_nothing_without_a_ctrl_c_and_leaves_other_handlers_alone(python_sigint):
    with ctrl_c_held():
        pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # someone else's handler: not replaced
    with ctrl_c_held():
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


@pytest.mark.parametrize("version", [0, None])
def test_a_checkpoint_of_another_format_is_refused_in_one_line_and_nothing_moves(tmp_path, version):
    ckpts = Checkpoints(tmp_path / "ckpt")
    for step in (1, 2):
        ckpts.save(step, {"w": jnp.arange(4.0)}, {"chunk": step})
    meta_file = tmp_path / "ckpt" / "2" / "meta" / "metadata"
    meta = json.loads(meta_file.read_text())
    assert meta["format_version"] == FORMAT_VERSION
    meta_file.write_text(json.dumps({k: v for k, v in meta.items() if k != "format_version" or version is not None}))
    if version is not None:
        meta_file.write_text(json.dumps(meta | {"format_version": version}))
    before = _tree(tmp_path)
    with pytest.raises(CheckpointError) as err:
        ckpts.restore_latest({"w": jnp.zeros(4)}, set_aside=True)  # refused, not skipped for checkpoint 1
    message = str(err.value)
    words = [os.path.join(ckpts.directory, "2"), f"checkpoint format {'none' if version is None else version}"]
    assert "\n" not in message and all(w in message for w in [*words, f"reads format {FORMAT_VERSION}"]), message
    assert _tree(tmp_path) == before and ckpts.steps() == [1, 2]
    ckpts.close()
