"""The paper's Q-network (Table 1) with a convolution that stays fast inside lax.scan.

    conv 16, 32, 64 filters, 3 x 3, stride 2, relu (VALID padding)
    dense 256, 128, relu
    dueling head: Q = V + A - mean(A) over the actions

Input: uint8 (..., 45, 80, 4) observations, scaled to [0, 1] inside the network.

XLA on CPU runs ``lax.conv`` inside a ``lax.scan``/``while`` body several times slower
than the same convolution jitted alone (jax issue 12868), and the training update runs
inside a scan. ``conv_impl="im2col"`` writes the 3 x 3 stride-2 convolution as nine
strided slices, concatenated, then one matmul, which XLA compiles to the same fast GEMM
in or out of a loop. ``"auto"`` (the default) picks im2col on CPU and ``lax.conv``
elsewhere (cuDNN is fast in loops). Both use the same parameters, so a network trained
with one runs with the other.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

CONV_IMPLS = ("auto", "xla", "im2col")


def resolve_conv_impl(impl: str) -> str:
    if impl not in CONV_IMPLS:
        raise ValueError(f"conv_impl must be one of {CONV_IMPLS}, got {impl!r}")
    if impl == "auto":
        return "im2col" if jax.default_backend() == "cpu" else "xla"
    return impl


def conv3x3_stride2(x: jax.Array, kernel: jax.Array, impl: str) -> jax.Array:
    """VALID 3 x 3 convolution with stride 2. x: (B, H, W, C_in); kernel: (3, 3, C_in, C_out)."""
    if impl == "xla":
        return jax.lax.conv_general_dilated(x, kernel, (2, 2), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    _, h, w, c_in = x.shape
    h_out, w_out = (h - 3) // 2 + 1, (w - 3) // 2 + 1
    patches = jnp.concatenate(
        [x[:, i : i + 2 * h_out - 1 : 2, j : j + 2 * w_out - 1 : 2, :] for i in range(3) for j in range(3)], axis=-1
    )  # (B, H_out, W_out, 9 C_in), (i, j, c) order = the kernel's row-major order
    return patches @ kernel.reshape(9 * c_in, -1)


class Conv3x3Stride2(nn.Module):
    features: int
    impl: str = "auto"

    @nn.compact
    def __call__(self, x):
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (3, 3, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        return conv3x3_stride2(x, kernel, resolve_conv_impl(self.impl)) + bias


class QNetwork(nn.Module):
    """Dueling Q-network: (..., H, W, K) uint8 -> (..., num_actions) float32."""

    num_actions: int = 5
    conv_features: Sequence[int] = (16, 32, 64)
    hidden: Sequence[int] = (256, 128)
    dueling: bool = True
    conv_impl: str = "auto"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        batch_shape = obs.shape[:-3]
        x = obs.reshape((-1,) + obs.shape[-3:]).astype(jnp.float32) / 255.0
        for features in self.conv_features:
            x = nn.relu(Conv3x3Stride2(features, self.conv_impl)(x))
        x = x.reshape(x.shape[0], -1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        if self.dueling:
            value = nn.Dense(1, name="value")(x)
            advantage = nn.Dense(self.num_actions, name="advantage")(x)
            q = dueling_aggregate(value, advantage)
        else:
            q = nn.Dense(self.num_actions, name="q")(x)
        return q.reshape(batch_shape + (self.num_actions,))


def dueling_aggregate(value: jax.Array, advantage: jax.Array) -> jax.Array:
    """Q = V + A - mean_a A (Wang et al. 2016, Eq. 9): V (..., 1), A (..., num_actions)."""
    return value + advantage - jnp.mean(advantage, axis=-1, keepdims=True)
