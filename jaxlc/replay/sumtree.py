"""A float32 sum tree in one flat array, for proportional prioritized replay.

Layout: ``tree`` has shape (2P,) with P a power of two >= the number of leaves; node 1
is the root, node n has children 2n and 2n + 1, leaves sit at P .. 2P - 1 (leaf i at
P + i) and node 0 is unused. Every inner node is *recomputed* from its two children
whenever a leaf below it changes (never incremented by a delta), so rounding cannot
accumulate: each node is exactly ``fl(left + right)``.

Sampling descends from the root with a value v in [0, total). Float32 rounding can make
``v >= left`` while the right subtree is empty, or make v overshoot a subtree's sum (the
cause of flashbax's issue 52, where zero-priority items were returned). The descent
here never enters a subtree whose sum is 0: it goes right only when the right sum is
positive and left only when the left sum is positive, so whenever the root is positive
the leaf reached has a positive priority. Batched updates may repeat a leaf: one of the
values wins and the ancestors are recomputed from the children actually stored, so the
tree stays consistent.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def num_tree_leaves(num_items: int) -> int:
    """P: the smallest power of two >= num_items (at least 1)."""
    return 1 << max(0, int(num_items) - 1).bit_length()


def tree_depth(tree: jax.Array) -> int:
    return (tree.shape[0] // 2).bit_length() - 1


def tree_from_leaves(leaves: jax.Array) -> jax.Array:
    """(M,) float32 leaf values -> (2P,) tree (padding leaves are 0)."""
    m = leaves.shape[0]
    p = num_tree_leaves(m)
    level = jnp.zeros((p,), jnp.float32).at[:m].set(leaves.astype(jnp.float32))
    levels = [level]
    while level.shape[0] > 1:
        level = level[0::2] + level[1::2]  # the same float32 op as the recomputation below
        levels.append(level)
    return jnp.concatenate([jnp.zeros((1,), jnp.float32)] + levels[::-1])


def tree_total(tree: jax.Array) -> jax.Array:
    """() float32 sum of all leaves."""
    return tree[1]


def tree_get(tree: jax.Array, leaf: jax.Array) -> jax.Array:
    """Leaf values at ``leaf`` (any int shape)."""
    return tree[tree.shape[0] // 2 + leaf]


def tree_set(tree: jax.Array, leaf: jax.Array, value: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Set leaves ``leaf`` (M,) to ``value`` (M,) where ``mask`` (M,) (default all), then
    recompute their ancestors from the children."""
    p = tree.shape[0] // 2
    leaf = leaf.reshape(-1).astype(jnp.int32)
    value = value.reshape(-1).astype(jnp.float32)
    if mask is None:
        node = p + leaf
        tree = tree.at[node].set(value)
    else:
        mask = mask.reshape(-1)
        tree = tree.at[jnp.where(mask, p + leaf, 2 * p)].set(value, mode="drop")  # masked-out: dropped
        node = jnp.where(mask, p + leaf, p)  # recomputing leaf 0's ancestors is harmless
    for _ in range(tree_depth(tree)):
        node = node // 2
        tree = tree.at[node].set(tree[2 * node] + tree[2 * node + 1])
    return tree


def tree_sample(tree: jax.Array, u: jax.Array) -> jax.Array:
    """Leaf indices (u.shape) drawn with probability leaf / total, from u in [0, 1).

    Never returns a zero leaf while the total is positive (see the module docstring)."""
    v = u.astype(jnp.float32) * tree[1]
    node = jnp.ones(u.shape, jnp.int32)
    for _ in range(tree_depth(tree)):
        left = tree[2 * node]
        right = tree[2 * node + 1]
        go_right = ((v >= left) & (right > 0)) | (left <= 0)
        v = jnp.where(go_right, v - left, v)
        node = 2 * node + go_right.astype(jnp.int32)
    return node - tree.shape[0] // 2
