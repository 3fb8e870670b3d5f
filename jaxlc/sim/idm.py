"""Intelligent Driver Model (Treiber, Hennecke and Helbing, 2000).

    a = a_max * [1 - (v / v0)^delta - (s* / s)^2]
    s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b)))

with gap ``s`` (bumper to bumper) and closing speed ``dv = v - v_leader``. The result is
clipped to ``[-max_decel, max_accel]``: plain IDM may demand any deceleration, real
brakes cannot deliver it, and that limit is what makes careless cut-ins dangerous.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# A gap this large means "no leader"; finite so that no inf * 0 appears in gradients
# or in the interaction term.
NO_LEADER_GAP = 1.0e4
_MIN_GAP = 0.1  # m, keeps s*/s finite when boxes touch or overlap


@struct.dataclass
class IDMParams:
    """IDM parameters. Each field is a scalar or broadcasts against the vehicles."""

    max_accel: jax.Array  # () or (n,) m/s^2, a_max
    comfort_decel: jax.Array  # () or (n,) m/s^2, b
    time_headway: jax.Array  # () or (n,) s, T
    min_gap: jax.Array  # () or (n,) m, s0 (jam distance, bumper to bumper)
    delta: jax.Array  # () or (n,) acceleration exponent
    max_decel: jax.Array  # () or (n,) m/s^2, physical braking limit (>= b)

    @classmethod
    def default(
        cls,
        *,
        max_accel: float = 1.5,
        comfort_decel: float = 2.0,
        time_headway: float = 1.5,
        min_gap: float = 2.0,
        delta: float = 4.0,
        max_decel: float = 8.0,
    ) -> IDMParams:
        """Every vehicle's IDM (the ego's and the traffic's in ``EnvParams.default()``)."""
        f = lambda v: jnp.asarray(v, jnp.float32)
        return cls(f(max_accel), f(comfort_decel), f(time_headway), f(min_gap), f(delta), f(max_decel))


def idm_acceleration(
    speed: jax.Array,  # (...,) m/s
    desired_speed: jax.Array,  # (...,) m/s, v0
    gap: jax.Array,  # (...,) m bumper to bumper; NO_LEADER_GAP when there is none
    closing_speed: jax.Array,  # (...,) m/s, v - v_leader
    p: IDMParams,
) -> jax.Array:
    """IDM acceleration (m/s^2), clipped to the vehicle's physical limits."""
    ratio = jnp.maximum(speed, 0.0) / jnp.maximum(desired_speed, 1e-3)
    # ratio ** delta as exp(delta log ratio): ratio >= 0, and XLA's general pow (which
    # must handle negative bases) is several times slower on CPU. log(0) = -inf -> 0.
    free = 1.0 - jnp.exp(p.delta * jnp.log(ratio))
    s_star = p.min_gap + jnp.maximum(
        0.0, speed * p.time_headway + speed * closing_speed / (2.0 * jnp.sqrt(p.max_accel * p.comfort_decel))
    )
    interaction = (s_star / jnp.maximum(gap, _MIN_GAP)) ** 2
    accel = p.max_accel * (free - interaction)
    return jnp.clip(accel, -p.max_decel, p.max_accel)
