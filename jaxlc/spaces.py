"""Observation and action spaces with gymnax's interface (``n``, ``shape``, ``dtype``,
``sample(key)``, ``contains(x)``), so gymnax-style code can query the env; jaxlc does not
depend on gymnax itself. ``jaxlc.interop.gymnasium`` converts them to gymnasium spaces.

Where gymnax is installed, ``Discrete(n)`` and ``Box(...)`` are also instances of gymnax's own
``gymnax.environments.spaces.Discrete`` / ``Box`` (a subclass of both, made on first use), so code
that checks ``isinstance`` against gymnax's spaces (rejax, for one) takes them; their attributes
and methods are the ones below. gymnax is imported then, not with jaxlc: importing it takes about as long as importing
jaxlc (its environments load matplotlib, seaborn and scipy), and ``import jaxlc`` stays light."""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


@functools.cache
def _gymnax_spaces():
    """gymnax's spaces module where gymnax is installed, else None."""
    try:
        from gymnax.environments import spaces
    except ImportError:
        return None
    return spaces


@functools.cache
def _with_gymnax_base(cls: type) -> type:
    """``cls``, made a subclass of its gymnax space too where gymnax is installed."""
    gymnax_spaces = _gymnax_spaces()
    if gymnax_spaces is None or issubclass(cls, gymnax_base := getattr(gymnax_spaces, cls._gymnax_name)):
        return cls
    namespace = {"__module__": cls.__module__, "__qualname__": cls.__qualname__, "__doc__": cls.__doc__}
    return type(cls.__name__, (cls, gymnax_base), namespace | {"_jaxlc_class": cls})


class _Space:
    _gymnax_name: str  # the gymnax space of the same values

    def __new__(cls, *args, **kwargs):
        return super().__new__(_with_gymnax_base(cls))

    def __reduce__(self):
        """Pickled as the call that made it: the class made on first use is no module attribute."""
        return getattr(type(self), "_jaxlc_class", type(self)), self._args()


class Discrete(_Space):
    """Integers 0 .. n - 1."""

    _gymnax_name = "Discrete"

    def __init__(self, num_categories: int, dtype: Any = jnp.int32):
        if num_categories < 1:
            raise ValueError(f"Discrete needs at least one category, got {num_categories}")
        self.n = int(num_categories)
        self.shape: tuple[int, ...] = ()
        self.dtype = jnp.dtype(dtype)

    def __repr__(self) -> str:
        return f"Discrete({self.n})"

    def _args(self) -> tuple:
        return self.n, self.dtype

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, self.shape, 0, self.n).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        return (x.shape == ()) & jnp.all((x >= 0) & (x < self.n))


class Box(_Space):
    """Arrays of ``shape`` with every element in [low, high]."""

    _gymnax_name = "Box"

    def __init__(self, low, high, shape: tuple[int, ...], dtype: Any = jnp.float32):
        self.low, self.high = low, high
        self.shape = tuple(int(s) for s in shape)
        self.dtype = jnp.dtype(dtype)

    def __repr__(self) -> str:
        return f"Box({self.low}, {self.high}, {self.shape}, {np.dtype(self.dtype).name})"

    def _args(self) -> tuple:
        return self.low, self.high, self.shape, self.dtype

    def sample(self, key: jax.Array) -> jax.Array:
        if jnp.issubdtype(self.dtype, jnp.integer):
            return jax.random.randint(key, self.shape, self.low, self.high + 1).astype(self.dtype)
        return jax.random.uniform(key, self.shape, minval=self.low, maxval=self.high).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        if tuple(x.shape) != self.shape:
            return jnp.bool_(False)
        return jnp.all((x >= self.low) & (x <= self.high))
