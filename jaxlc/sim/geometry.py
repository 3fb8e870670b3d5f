"""Geometry helpers: oriented-box overlap and the pixel coverage of intervals."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def boxes_overlap(
    center_a: jax.Array,  # (..., 2) m
    direction_a: jax.Array,  # (..., 2) unit vector along box a's length
    half_a: jax.Array,  # (..., 2) m, half length and half width of box a
    center_b: jax.Array,  # (..., 2) m
    direction_b: jax.Array,  # (..., 2) unit vector along box b's length
    half_b: jax.Array,  # (..., 2) m
) -> jax.Array:
    """Separating-axis test for two oriented rectangles.

    Two convex rectangles are disjoint iff their projections onto one of the four edge
    normals do not overlap. Touching boxes (distance exactly zero) count as disjoint.
    Directions instead of angles keep trigonometry out of the 0.02 s loop.
    """
    d = center_b - center_a
    ax, ay = direction_a[..., 0], direction_a[..., 1]
    bx, by = direction_b[..., 0], direction_b[..., 1]
    la, wa = half_a[..., 0], half_a[..., 1]
    lb, wb = half_b[..., 0], half_b[..., 1]
    # With unit axes u and normals n = perp(u), the extent of one box along the other's
    # axes only needs |cos| and |sin| of the angle between them: six dot products in all.
    cos = jnp.abs(ax * bx + ay * by)
    sin = jnp.abs(ax * by - ay * bx)
    dx, dy = d[..., 0], d[..., 1]
    separated = (
        (jnp.abs(dx * ax + dy * ay) >= la + lb * cos + wb * sin)  # on a's length axis
        | (jnp.abs(dy * ax - dx * ay) >= wa + lb * sin + wb * cos)  # on a's width axis
        | (jnp.abs(dx * bx + dy * by) >= lb + la * cos + wa * sin)
        | (jnp.abs(dy * bx - dx * by) >= wb + la * sin + wa * cos)
    )
    return ~separated


def heading_direction(speed: jax.Array, lateral_speed: jax.Array) -> jax.Array:
    """(..., 2) unit vector of the velocity (speed floored at 0.1 m/s, so never zero)."""
    vx = jnp.maximum(speed, 0.1)
    inv = jax.lax.rsqrt(vx * vx + lateral_speed * lateral_speed)
    return jnp.stack([vx * inv, lateral_speed * inv], axis=-1)


def interval_coverage(
    lo: jax.Array,  # (...,) m, interval start
    hi: jax.Array,  # (...,) m, interval end
    origin: jax.Array,  # () m, start of pixel 0
    pixel_size: float,  # m
    num_pixels: int,
) -> jax.Array:
    """Fraction of each pixel of a 1-D grid that lies inside [lo, hi]: (..., num_pixels).

    The outer product of a row and a column coverage is the exact area coverage of an
    axis-aligned box, which gives anti-aliased, sub-pixel-accurate rasters cheaply.
    """
    edges = origin + pixel_size * jnp.arange(num_pixels, dtype=jnp.float32)
    left = jnp.maximum(lo[..., None], edges)
    right = jnp.minimum(hi[..., None], edges + pixel_size)
    return jnp.clip(right - left, 0.0, pixel_size) / pixel_size


def periodic_coverage(
    origin: jax.Array,  # () m, start of pixel 0
    pixel_size: float,
    num_pixels: int,
    period: float,
    on_length: float,
) -> jax.Array:
    """Coverage of each pixel by the pattern 'on for on_length, off for the rest' of period.

    Uses the closed-form integral of the indicator, so dashes do not alias.
    """

    def integral(x):
        return jnp.floor(x / period) * on_length + jnp.minimum(jnp.mod(x, period), on_length)

    edges = origin + pixel_size * jnp.arange(num_pixels + 1, dtype=jnp.float32)
    acc = integral(edges)
    return (acc[1:] - acc[:-1]) / pixel_size
