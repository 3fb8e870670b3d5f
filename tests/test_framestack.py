import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc.framestack import push_frame, push_or_restart, repeat_frame


def plain_push(stack, frame):
    return np.concatenate([stack[..., 1:], frame[..., None]], axis=-1)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_fast_paths_match_the_plain_definition(k):
    rng = np.random.default_rng(k)
    stack = rng.integers(0, 256, (5, 7, k), dtype=np.uint8)
    frame = rng.integers(0, 256, (5, 7), dtype=np.uint8)
    first = rng.integers(0, 256, (5, 7), dtype=np.uint8)
    np.testing.assert_array_equal(jax.jit(push_frame)(stack, frame), plain_push(stack, frame))
    np.testing.assert_array_equal(jax.jit(repeat_frame, static_argnums=1)(first, k), np.repeat(first[..., None], k, -1))
    for done in (False, True):
        got = jax.jit(push_or_restart)(stack, frame, jnp.bool_(done), first)
        want = np.repeat(first[..., None], k, -1) if done else plain_push(stack, frame)
        np.testing.assert_array_equal(got, want)


def test_vmapped_restart_is_per_environment():
    rng = np.random.default_rng(0)
    stack = rng.integers(0, 256, (3, 4, 6, 4), dtype=np.uint8)
    frame = rng.integers(0, 256, (3, 4, 6), dtype=np.uint8)
    first = rng.integers(0, 256, (3, 4, 6), dtype=np.uint8)
    done = jnp.array([True, False, True])
    got = np.asarray(jax.vmap(push_or_restart)(stack, frame, done, first))
    np.testing.assert_array_equal(got[1], plain_push(stack[1], frame[1]))
    np.testing.assert_array_equal(got[2], np.repeat(first[2][..., None], 4, -1))
