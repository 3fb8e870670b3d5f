import os
import signal

import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc.training.checkpoint import Checkpoints, ctrl_c_held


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
    assert meta == {"chunk": 1}
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # Ctrl-C works again


def test_ctrl_c_held_raises_nothing_without_a_ctrl_c_and_leaves_other_handlers_alone(python_sigint):
    with ctrl_c_held():
        pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # someone else's handler: not replaced
    with ctrl_c_held():
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
