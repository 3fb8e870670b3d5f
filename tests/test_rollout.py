import jax
import numpy as np

from jaxlc.evaluation.policies import POLICIES, always_right_policy, maintain_policy
from jaxlc.evaluation.rollout import episode_outcomes


def test_episode_outcomes_count_each_episode_once(env, params):
    run = jax.jit(lambda key, policy: episode_outcomes(env, policy, key, params, 64), static_argnums=1)
    right = jax.tree.map(np.asarray, run(jax.random.key(0), always_right_policy))
    ends = right.success.astype(int) + right.collision + right.failure + right.truncated
    np.testing.assert_array_equal(ends, 1)  # exactly one outcome per episode
    assert right.success.mean() > 0.4 and right.collision.any()  # careless but often lucky
    assert np.all(right.length >= 1) and not right.traffic_collision.any()
    maintain = jax.tree.map(np.asarray, run(jax.random.key(0), maintain_policy))
    assert maintain.failure.all()  # never leaves lane 0
    np.testing.assert_allclose(maintain.lateral_position, 0.0, atol=1e-3)


def test_reference_policies_are_registered():
    assert {"maintain", "random", "right", "expert", "human_like"} <= set(POLICIES)
