"""Observation and action spaces with gymnax's interface (``n``, ``shape``, ``dtype``,
``sample(key)``, ``contains(x)``), so gymnax-style code can query the env; jaxlc does not
depend on gymnax itself. ``jaxlc.interop.gymnasium`` converts them to gymnasium spaces."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


class Discrete:
    """Integers 0 .. n - 1."""

    def __init__(self, num_categories: int, dtype: Any = jnp.int32):
        if num_categories < 1:
            raise ValueError(f"Discrete needs at least one category, got {num_categories}")
        self.n = int(num_categories)
        self.shape: tuple[int, ...] = ()
        self.dtype = jnp.dtype(dtype)

    def __repr__(self) -> str:
        return f"Discrete({self.n})"

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, self.shape, 0, self.n).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        return (x.shape == ()) & jnp.all((x >= 0) & (x < self.n))


class Box:
    """Arrays of ``shape`` with every element in [low, high]."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype: Any = jnp.float32):
        self.low, self.high = low, high
        self.shape = tuple(int(s) for s in shape)
        self.dtype = jnp.dtype(dtype)

    def __repr__(self) -> str:
        return f"Box({self.low}, {self.high}, {self.shape}, {np.dtype(self.dtype).name})"

    def sample(self, key: jax.Array) -> jax.Array:
        if jnp.issubdtype(self.dtype, jnp.integer):
            return jax.random.randint(key, self.shape, self.low, self.high + 1).astype(self.dtype)
        return jax.random.uniform(key, self.shape, minval=self.low, maxval=self.high).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        if tuple(x.shape) != self.shape:
            return jnp.bool_(False)
        return jnp.all((x >= self.low) & (x <= self.high))
