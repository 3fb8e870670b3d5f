"""Decision rules of trained Q-networks: the argmax with decision-time caution, and one
decision for an ensemble of networks (``eval.change_margin``, ``jaxlc analyse caution``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlc import actions


def cautious_argmax(q: jax.Array, change_margin: jax.Array | float) -> jax.Array:
    """(..., A) scores -> (...,) int32 decisions: the argmax, except that a lane-change
    action is taken only where it beats the best decision in lane by ``change_margin``, and
    that decision otherwise (0: the plain argmax). Decision-time caution: a change the
    network barely prefers waits a decision. (During a change, or toward a lane that does
    not exist, a lane action only holds the speed, so there the swap changes the speed.)"""
    best = jnp.argmax(q, axis=-1)
    return _hold_unless(q, best, _lead(q, best), change_margin)


def _lead(q: jax.Array, action: jax.Array) -> jax.Array:
    """(..., A), (...,) -> (...,): how far ``action``'s score beats the best decision in lane."""
    in_lane = q[..., : actions.LANE_LEFT]  # maintain, accelerate, brake; the two changes come last
    return jnp.take_along_axis(q, action[..., None], axis=-1)[..., 0] - in_lane.max(axis=-1)


def _hold_unless(q: jax.Array, best: jax.Array, lead: jax.Array, change_margin) -> jax.Array:
    """``best``, except a lane-change action whose ``lead`` is under the margin: then q's best in lane."""
    hesitate = (best >= actions.LANE_LEFT) & (lead < change_margin)
    return jnp.where(hesitate, jnp.argmax(q[..., : actions.LANE_LEFT], axis=-1), best).astype(jnp.int32)


ENSEMBLE_RULES = ("mean", "unanimous")


def ensemble_argmax(q: jax.Array, change_margin: jax.Array | float, rule: str) -> jax.Array:
    """(M, A) scores of M networks -> () int32: one decision for the ensemble. Both rules
    take the argmax of the members' mean; "mean" then applies the change margin to the
    mean (``cautious_argmax`` of it), "unanimous" takes a lane-change action only where
    *every* member's own score for it beats that member's best decision in lane by the
    margin (a veto for any member that would rather wait), the mean's best in lane otherwise."""
    if rule not in ENSEMBLE_RULES:
        raise ValueError(f"ensemble rule {rule!r}: expected one of {ENSEMBLE_RULES}")
    mean = q.mean(axis=0)
    if rule == "mean":
        return cautious_argmax(mean, change_margin)
    best = jnp.argmax(mean)
    return _hold_unless(mean, best, _lead(q, jnp.broadcast_to(best, q.shape[:1])).min(), change_margin)


def ensemble_name(method: str, rule: str, members: int) -> str:
    """An ensemble's label in tables: ``method``'s ``members`` seed networks deciding by ``rule``."""
    return f"{method}, {members} seeds together ({rule})"
