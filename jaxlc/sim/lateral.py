"""Lateral motion: quintic lane-change trajectories and the ego's PID tracker.

A lane change from lateral position y0 to y1 over duration D follows the minimum-jerk
quintic  y(t) = y0 + (y1 - y0) * (10 tau^3 - 15 tau^4 + 6 tau^5),  tau = t / D,
which starts and ends with zero lateral speed and acceleration. Its peak lateral
speed is 1.875 |y1 - y0| / D, reached at tau = 0.5: with 3.5 m lanes and the default
5.5 s the ego peaks at 1.19 m/s, under the 1.3 m/s of the paper's Fig. 4.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

PEAK_SPEED_FACTOR = 1.875  # max over tau of d/dtau (10 tau^3 - 15 tau^4 + 6 tau^5)


def quintic_profile(elapsed: jax.Array, duration: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Shape s(tau) in [0, 1] and its first two time derivatives (1/s, 1/s^2)."""
    tau = jnp.clip(elapsed / duration, 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / duration
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2
    inside = (elapsed >= 0.0) & (elapsed < duration)
    return s, jnp.where(inside, ds, 0.0), jnp.where(inside, dds, 0.0)


def lane_change_reference(
    start_y: jax.Array,  # (...,) m
    end_y: jax.Array,  # (...,) m
    elapsed: jax.Array,  # (...,) s since the change began
    duration: jax.Array,  # (...,) s
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Reference lateral position, speed and acceleration along the quintic."""
    s, ds, dds = quintic_profile(elapsed, duration)
    dy = end_y - start_y
    return start_y + dy * s, dy * ds, dy * dds


def pid_lateral_accel(
    y: jax.Array,  # () m
    lateral_speed: jax.Array,  # () m/s
    integral: jax.Array,  # () m s, integral of the position error
    y_ref: jax.Array,
    vy_ref: jax.Array,
    ay_ref: jax.Array,
    kp: jax.Array,
    ki: jax.Array,
    kd: jax.Array,
    max_accel: jax.Array,
) -> jax.Array:
    """PID on the lateral position error with the reference acceleration fed forward."""
    error = y_ref - y
    accel = ay_ref + kp * error + ki * integral + kd * (vy_ref - lateral_speed)
    return jnp.clip(accel, -max_accel, max_accel)
