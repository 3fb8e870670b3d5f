"""Frame stacks of shape (H, W, K) uint8, oldest frame first.

With K innermost, XLA on CPU moves such stacks byte by byte, which made pushing a
frame and repeating the first one the most expensive part of a step. For K = 2 or 4 the
K bytes of a pixel are viewed as one uint16 / uint32 instead: pushing a frame is then a
shift and an or per pixel, and repeating one a multiplication. The views rely on
little-endian memory, which CPUs and GPUs that JAX supports have; the tests check the
fast path against the plain one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_PACKED = {2: (jnp.uint16, 0x0101), 4: (jnp.uint32, 0x01010101)}


def repeat_frame(frame: jax.Array, k: int) -> jax.Array:
    """(H, W) uint8 -> (H, W, k) uint8, the frame k times."""
    if k in _PACKED:
        dtype, ones = _PACKED[k]
        return jax.lax.bitcast_convert_type(frame.astype(dtype) * dtype(ones), jnp.uint8)
    return jnp.repeat(frame[..., None], k, axis=-1)


def push_frame(stack: jax.Array, frame: jax.Array) -> jax.Array:
    """Drop the oldest frame of (H, W, k) uint8 and append (H, W) uint8 as the newest."""
    k = stack.shape[-1]
    if k in _PACKED:
        dtype, _ = _PACKED[k]
        packed = jax.lax.bitcast_convert_type(stack, dtype)
        shift = dtype(8 * (k - 1))
        return jax.lax.bitcast_convert_type((packed >> dtype(8)) | (frame.astype(dtype) << shift), jnp.uint8)
    return jnp.concatenate([stack[..., 1:], frame[..., None]], axis=-1)


def push_or_restart(stack: jax.Array, frame: jax.Array, done: jax.Array, first_frame: jax.Array) -> jax.Array:
    """push_frame(stack, frame), or where ``done`` a fresh stack of ``first_frame``: one pass."""
    k = stack.shape[-1]
    if k in _PACKED:
        dtype, ones = _PACKED[k]
        packed = jax.lax.bitcast_convert_type(stack, dtype)
        pushed = (packed >> dtype(8)) | (frame.astype(dtype) << dtype(8 * (k - 1)))
        fresh = first_frame.astype(dtype) * dtype(ones)
        return jax.lax.bitcast_convert_type(jnp.where(done, fresh, pushed), jnp.uint8)
    return jnp.where(done, repeat_frame(first_frame, k), push_frame(stack, frame))
