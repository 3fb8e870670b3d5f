"""D3QN pieces, the two convolutions, and behaviour cloning."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc.agent import bc, d3qn
from jaxlc.agent.networks import QNetwork, conv3x3_stride2, dueling_aggregate
from jaxlc.config import Config, load_config

PAPER = load_config("paper")  # Table 2
TINY = Config().agent_config(num_actions=2, conv_features=(8,), hidden=(32,), target_update="period", target_period=25)


def test_conv_implementations_agree_with_a_naive_convolution():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 9, 11, 3)).astype(np.float32)
    k = rng.normal(size=(3, 3, 3, 4)).astype(np.float32)
    naive = np.zeros((2, 4, 5, 4), np.float32)
    for i in range(4):
        for j in range(5):
            naive[:, i, j] = np.einsum("bhwc,hwco->bo", x[:, 2 * i : 2 * i + 3, 2 * j : 2 * j + 3], k)
    for impl in ("xla", "im2col"):
        np.testing.assert_allclose(conv3x3_stride2(jnp.asarray(x), jnp.asarray(k), impl), naive, rtol=1e-4, atol=1e-4)


def test_paper_network_shapes_and_shared_parameters():
    obs = jax.random.randint(jax.random.key(0), (3, 45, 80, 4), 0, 256).astype(jnp.uint8)
    params = jax.jit(QNetwork(conv_impl="xla").init)(jax.random.key(1), obs)
    q_xla = jax.jit(QNetwork(conv_impl="xla").apply)(params, obs)
    q_im2col = jax.jit(QNetwork(conv_impl="im2col").apply)(params, obs)
    chex.assert_shape(q_xla, (3, 5))
    np.testing.assert_allclose(q_xla, q_im2col, rtol=1e-4, atol=1e-5)
    shapes = jax.tree.map(jnp.shape, params)["params"]
    assert [shapes[f"Conv3x3Stride2_{i}"]["kernel"][-1] for i in range(3)] == [16, 32, 64]
    assert shapes["Dense_0"]["kernel"] == (4 * 9 * 64, 256) and shapes["Dense_1"]["kernel"] == (256, 128)
    chex.assert_shape(QNetwork().apply(params, obs[0]), (5,))  # unbatched input works too


def test_dueling_aggregation():
    value = jnp.array([[2.0]])
    advantage = jnp.array([[1.0, 3.0, 5.0]])
    np.testing.assert_allclose(dueling_aggregate(value, advantage), [[0.0, 2.0, 4.0]])
    # A constant shift of the advantages leaves Q unchanged (identifiability).
    np.testing.assert_allclose(dueling_aggregate(value, advantage + 7.0), [[0.0, 2.0, 4.0]])


def test_double_q_target_by_hand():
    q_next_online = jnp.array([[1.0, 3.0, 2.0], [5.0, 0.0, 1.0]])
    q_next_target = jnp.array([[10.0, 20.0, 30.0], [7.0, 8.0, 9.0]])
    target = d3qn.double_q_target(q_next_online, q_next_target, jnp.array([1.0, -1.0]), jnp.array([0.9, 0.0]))
    np.testing.assert_allclose(target, [1.0 + 0.9 * 20.0, -1.0])  # online picks, target evaluates


def test_split_means_and_large_margin_by_hand():
    demo, agent = d3qn.split_mean(jnp.array([1.0, 2.0, 3.0, 10.0]), jnp.array([True, False, False, True]))
    assert float(demo) == pytest.approx(5.5) and float(agent) == pytest.approx(2.5)
    demo, agent = d3qn.split_mean(jnp.array([1.0, 2.0]), jnp.array([False, False]))
    assert float(demo) == 0.0 and float(agent) == pytest.approx(1.5)
    q = jnp.array([[1.0, 0.5, 0.9]])
    # max(1 + 0, 0.5 + 0.8, 0.9 + 0.8) - 1 = 0.7 for expert action 0
    np.testing.assert_allclose(d3qn.large_margin(q, jnp.array([0]), jnp.float32(0.8)), [0.7], rtol=1e-6)


def chain_batch():
    """A 4-state chain: action 0 moves right (reward 1 on leaving s3, terminal), action 1
    ends the episode at once with reward 0. Q*(s_i, 0) = 0.9^(3-i), Q*(s_i, 1) = 0."""
    obs = np.zeros((4, 7, 7, 1), np.uint8)
    for i in range(4):
        obs[i, :, i] = 255  # state i: column i lit
    nxt = np.concatenate([obs[1:], obs[:1]])  # s3's successor is terminal (unused: discount 0)
    both = lambda a: np.concatenate([a, a])
    return d3qn.Batch(
        obs=jnp.asarray(both(obs)),
        action=jnp.asarray([0] * 4 + [1] * 4, jnp.int32),
        reward=jnp.asarray([0, 0, 0, 1] + [0] * 4, jnp.float32),
        discount=jnp.asarray([0.9, 0.9, 0.9, 0.0] + [0.0] * 4, jnp.float32),
        next_obs=jnp.asarray(both(nxt)),
        is_demo=jnp.asarray([True, False] * 4),
        weight=jnp.ones(8, jnp.float32),
    )


@pytest.mark.parametrize("twin", [False, True])
def test_d3qn_learns_the_exact_q_values_of_a_chain(twin):
    config = TINY.__class__(**{**TINY.__dict__, "twin": twin})
    hyper = PAPER.hyper_params(learning_rate=3e-3)
    batch = chain_batch()

    @jax.jit
    def train(key):
        state = d3qn.init(key, config, (7, 7, 1))
        state, _ = jax.lax.scan(lambda s, _: (d3qn.update(s, batch, hyper, config)[0], None), state, None, length=1500)
        return d3qn.q_values(state.params, batch.obs[:4], config)

    q = np.asarray(train(jax.random.key(0)))
    np.testing.assert_allclose(q[:, 0], [0.729, 0.81, 0.9, 1.0], atol=0.03)
    np.testing.assert_allclose(q[:, 1], 0.0, atol=0.03)


def test_td_errors_match_a_hand_computation_on_the_network():
    config = TINY
    state = d3qn.init(jax.random.key(3), config, (7, 7, 1))
    target = jax.tree.map(lambda p: p * 0.5, state.params)  # a distinct target network
    batch = chain_batch()
    net = config.network()
    q = net.apply(state.params, batch.obs)
    q_next_online = net.apply(state.params, batch.next_obs)
    q_next_target = net.apply(target, batch.next_obs)
    best = np.argmax(np.asarray(q_next_online), axis=1)
    want = np.asarray(batch.reward) + np.asarray(batch.discount) * np.asarray(q_next_target)[np.arange(8), best]
    want = want - np.asarray(q)[np.arange(8), np.asarray(batch.action)]
    loss, (td, _) = d3qn.loss_fn(state.params, target, batch, PAPER.hyper_params(), config)
    np.testing.assert_allclose(td, want, rtol=1e-5, atol=1e-6)
    demo = np.asarray(batch.is_demo)
    assert float(loss) == pytest.approx(np.mean(want[demo] ** 2) + np.mean(want[~demo] ** 2), rel=1e-5)


def test_teacher_margin_by_hand():
    """The teacher term: the large margin toward teacher_action, averaged over labelled
    agent samples only (demos have their own term, -1 = no label), times its weight."""
    config = dataclasses.replace(TINY, teacher_margin=True)
    state = d3qn.init(jax.random.key(4), config, (7, 7, 1))
    labels = jnp.asarray([1, 1, 0, 0, 1, -1, 1, 0], jnp.int32)  # is_demo: even positions
    batch = chain_batch().replace(teacher_action=labels)
    hyper = PAPER.hyper_params(teacher_margin_weight=2.0)
    q = config.network().apply(state.params, batch.obs)
    per = np.asarray(d3qn.large_margin(q, jnp.maximum(labels, 0), hyper.margin))
    want = per[[1, 3, 7]].mean()  # agent rows with a label
    base, _ = d3qn.loss_fn(state.params, state.target_params, batch, hyper, TINY)
    loss, (_, metrics) = d3qn.loss_fn(state.params, state.target_params, batch, hyper, config)
    assert float(metrics["margin_teacher"]) == pytest.approx(want, rel=1e-5)
    assert float(loss) == pytest.approx(float(base) + 2.0 * want, rel=1e-5)
    with pytest.raises(ValueError, match="teacher_action"):
        d3qn.loss_fn(state.params, state.target_params, chain_batch(), hyper, config)


def test_teacher_margin_overrules_the_td_loss_where_it_labels():
    """On the chain, Q-learning prefers action 0 everywhere; a teacher that labels every
    agent sample with action 1 makes action 1 greedy in those states (s1, s3: the chain's
    agent rows) when weighted enough, and leaves the demo-only states (s0, s2) alone."""
    config = dataclasses.replace(TINY, teacher_margin=True)
    batch = chain_batch().replace(teacher_action=jnp.ones(8, jnp.int32))
    paper = PAPER.hyper_params(learning_rate=3e-3)  # outside jit: it reads and validates the paper config

    @jax.jit
    def greedy_after(weight):
        hyper = paper.replace(teacher_margin_weight=weight)
        state = d3qn.init(jax.random.key(0), config, (7, 7, 1))
        state, _ = jax.lax.scan(lambda s, _: (d3qn.update(s, batch, hyper, config)[0], None), state, None, length=800)
        return d3qn.greedy(state.params, batch.obs[:4], config)

    np.testing.assert_array_equal(greedy_after(0.0), [0, 0, 0, 0])
    np.testing.assert_array_equal(greedy_after(5.0), [0, 1, 0, 1])


def test_target_network_copies_on_period_and_moves_with_polyak():
    batch = chain_batch()
    hyper = PAPER.hyper_params(learning_rate=1e-3)
    state = d3qn.init(jax.random.key(0), TINY, (7, 7, 1))
    step = jax.jit(lambda s: d3qn.update(s, batch, hyper, TINY)[0])
    first = state
    for _ in range(24):
        state = step(state)
    chex.assert_trees_all_equal(state.target_params, first.target_params)  # not yet
    state = step(state)  # the 25th update copies
    chex.assert_trees_all_equal(state.target_params, state.params)
    polyak = TINY.__class__(**{**TINY.__dict__, "target_update": "polyak"})
    s0 = d3qn.init(jax.random.key(0), polyak, (7, 7, 1))
    s1 = jax.jit(lambda s: d3qn.update(s, batch, hyper.replace(polyak_tau=jnp.float32(0.5)), polyak)[0])(s0)
    expected = jax.tree.map(lambda p, t: 0.5 * p + 0.5 * t, s1.params, s0.target_params)
    chex.assert_trees_all_close(s1.target_params, expected, rtol=1e-6)


def test_different_seeds_give_different_initial_parameters():
    states = jax.vmap(lambda k: d3qn.init(k, TINY, (7, 7, 1)))(jax.random.split(jax.random.key(0), 3))
    kernels = np.asarray(states.params["params"]["Dense_0"]["kernel"])
    assert not np.allclose(kernels[0], kernels[1]) and not np.allclose(kernels[1], kernels[2])


def test_epsilon_schedule_and_exploration():
    hyper = PAPER.hyper_params(epsilon_decay_steps=100.0)
    assert float(d3qn.epsilon(jnp.float32(0), hyper)) == pytest.approx(1.0)
    assert float(d3qn.epsilon(jnp.float32(50), hyper)) == pytest.approx(0.55)
    assert float(d3qn.epsilon(jnp.float32(1e6), hyper)) == pytest.approx(0.1)
    state = d3qn.init(jax.random.key(0), TINY, (7, 7, 1))
    obs = chain_batch().obs
    greedy = d3qn.greedy(state.params, obs, TINY)
    np.testing.assert_array_equal(
        d3qn.epsilon_greedy(jax.random.key(1), state.params, obs, jnp.float32(0.0), TINY), greedy
    )
    many = jax.vmap(lambda k: d3qn.epsilon_greedy(k, state.params, obs, jnp.float32(1.0), TINY))(
        jax.random.split(jax.random.key(2), 200)
    )
    assert set(np.unique(np.asarray(many))) == {0, 1}


def test_behaviour_cloning_fits_a_small_expert_set(env, params):
    from jaxlc.demos.generate import generate_demos

    demos = generate_demos(env, params, jax.random.key(7), 3)
    obs, acts = jnp.asarray(demos.observations()), jnp.asarray(demos.actions)
    config = Config().agent_config(conv_features=(8, 16, 16), hidden=(64,))
    hyper = Config().bc_hyper(learning_rate=1e-3, batch_size=32, max_steps=300)
    params_bc, losses, _ = jax.jit(lambda k: bc.train_bc(k, obs, acts, config, hyper))(jax.random.key(0))
    assert float(losses[-20:].mean()) < 0.5 * float(losses[:20].mean())
    _, acc = jax.jit(lambda p: bc.bc_loss(p, obs, acts, config))(params_bc)
    assert float(acc) >= 0.95


def test_d3qn_learns_the_chain_from_the_replay_buffer():
    """The same chain, stored as demonstration episodes and sampled through jaxlc.replay."""
    from jaxlc import EnvConfig, EnvParams
    from jaxlc import replay as R
    from jaxlc.demos.format import DemoSet, Episode, make_metadata

    states = np.asarray(chain_batch().obs[:4, ..., 0])  # (4, 7, 7): one frame per state
    terminal = np.zeros((1, 7, 7), np.uint8)
    # Episode 0 walks the chain with action 0; episodes 1-4 quit at once from s0..s3.
    walk = Episode(
        np.concatenate([states, terminal]), [0, 0, 0, 0], [0, 0, 0, 1], [False] * 3 + [True], [False] * 4, True, False
    )
    quits = [Episode(np.concatenate([s[None], terminal]), [1], [0], [True], [False], True, False) for s in states]
    metadata = make_metadata(EnvConfig(obs_height=7, obs_width=7, frame_stack=1), EnvParams.default(), "expert")
    demos = DemoSet.from_episodes([walk, *quits], metadata)
    rcfg = R.ReplayConfig(capacity=8, num_envs=1, obs_height=7, obs_width=7, frame_stack=1, prioritized=False)
    store = R.demo_store_from(demos, rcfg)
    replay = R.init(rcfg, jnp.zeros((1, 7, 7, 1), jnp.uint8))  # no agent data: batches are all demos
    hyper = PAPER.hyper_params(learning_rate=3e-3)

    @jax.jit
    def train(key):
        def body(state, k):
            batch = R.sample(k, replay, store, 16, "ratio", demo_share=1.0, gamma=0.9)
            return d3qn.update(state, batch, hyper, TINY)[0], None  # a replay.Batch as it comes

        k_init, k_run = jax.random.split(key)
        state = d3qn.init(k_init, TINY, (7, 7, 1))
        state, _ = jax.lax.scan(body, state, jax.random.split(k_run, 1500))
        return d3qn.q_values(state.params, chain_batch().obs[:4], TINY)

    q = np.asarray(train(jax.random.key(0)))
    np.testing.assert_allclose(q[:, 0], [0.729, 0.81, 0.9, 1.0], atol=0.04)
    np.testing.assert_allclose(q[:, 1], 0.0, atol=0.04)
