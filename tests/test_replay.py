"""Replay buffer: stacks rebuilt by index, wrap-around, demos, sampling modes, n-step, PER.

Tiny frames (6 x 8) and small capacities, except for the test against the real
environment. Every frame of the synthetic rollouts carries a unique id in its first two
pixels, so a stack that mixes episodes or picks a wrong frame cannot go unnoticed."""

from functools import partial

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxlc import LaneChangeEnv
from jaxlc import replay as R
from jaxlc.demos import format as demo_format
from jaxlc.replay.sumtree import tree_depth, tree_from_leaves, tree_get, tree_sample, tree_set

H, W, K = 6, 8, 4


# --- helpers ------------------------------------------------------------------------------
def frame_with_id(i: int, rng) -> np.ndarray:
    f = rng.integers(0, 256, (H, W), dtype=np.uint8)
    f[0, 0], f[0, 1] = i % 256, i // 256
    return f


def fake_rollout(num_envs: int, steps: int, seed: int = 0, p_end: float = 0.15, min_len: int = 1):
    """Auto-reset steps like the env's: (obs, final_obs, next_obs) (steps, N, H, W, K),
    reward / terminated / truncated / action (steps, N)."""
    rng = np.random.default_rng(seed)
    counter = iter(range(1, 10**6))
    repeat = lambda f: np.repeat(f[..., None], K, -1)
    push = lambda s, f: np.concatenate([s[..., 1:], f[..., None]], -1)
    stack = [repeat(frame_with_id(next(counter), rng)) for _ in range(num_envs)]
    length = [0] * num_envs
    rec = {k: [] for k in ("obs", "final", "next", "reward", "terminated", "truncated", "action")}
    for _ in range(steps):
        row = {k: [] for k in rec}
        for e in range(num_envs):
            final = push(stack[e], frame_with_id(next(counter), rng))
            length[e] += 1
            done = length[e] >= min_len and rng.random() < p_end
            term = done and rng.random() < 0.5
            nxt = repeat(frame_with_id(next(counter), rng)) if done else final
            for k, v in zip(rec, (stack[e], final, nxt, rng.normal(), term, done and not term, rng.integers(0, 5))):
                row[k].append(v)
            stack[e] = nxt
            length[e] = 0 if done else length[e]
        for k, column in rec.items():
            column.append(np.stack(row[k]))
    out = {k: np.stack(v) for k, v in rec.items()}
    out["reward"] = out["reward"].astype(np.float32)
    out["action"] = out["action"].astype(np.int32)
    return out


def fill(config, rec, demos=None, upto=None):
    state = R.init(config, jnp.asarray(rec["obs"][0]), demos)
    for t in range(rec["obs"].shape[0] if upto is None else upto):
        state = ADD(
            state,
            rec["action"][t],
            rec["reward"][t],
            rec["terminated"][t],
            rec["truncated"][t],
            rec["final"][t],
            rec["next"][t],
        )
    return state


def brute_valid(state, rec_len: int) -> np.ndarray:
    """(N, steps) validity recomputed from the write counters, transition by transition."""
    cfg = state.config
    count, fc = int(state.count), np.asarray(state.frame_count)
    fidx, first = np.asarray(state.frame_idx), np.asarray(state.first_idx)
    out = np.zeros((cfg.num_envs, rec_len), bool)
    for e in range(cfg.num_envs):
        for t in range(max(0, count - cfg.transitions_per_env), count):
            s = t % cfg.transitions_per_env
            oldest = max(first[e, s], fidx[e, s] - K + 1)
            out[e, t] = oldest >= fc[e] - (cfg.frames_per_env - 1)
    return out


def reference_n_step(rec, e, t, count, n, gamma):
    ret, k, terminal = 0.0, 0, False
    for j in range(n):
        if t + j >= count:
            break
        ret += gamma**j * float(rec["reward"][t + j, e])
        k += 1
        if rec["terminated"][t + j, e] or rec["truncated"][t + j, e]:
            terminal = bool(rec["terminated"][t + j, e])
            break
    ended = rec["terminated"][t + k - 1, e] or rec["truncated"][t + k - 1, e]
    return ret, (0.0 if terminal else gamma**k), k, rec["final" if ended else "next"][t + k - 1, e]


def make_demoset(lengths, seed=1, terminated_last=None) -> demo_format.DemoSet:
    rng = np.random.default_rng(seed)
    lengths = [int(n) for n in lengths]
    terminated_last = [True] * len(lengths) if terminated_last is None else list(terminated_last)
    episodes, frame_id = [], 5000
    for n, term in zip(lengths, terminated_last):
        ends = np.arange(n) == n - 1
        episodes.append(
            demo_format.Episode(
                frames=np.stack([frame_with_id(frame_id + i, rng) for i in range(n + 1)]),
                actions=rng.integers(0, 5, n),
                rewards=rng.normal(size=n),
                terminated=ends & term,
                truncated=ends & (not term),
                success=True,
                collision=False,
            )
        )
        frame_id += n + 1
    metadata = {
        "format_version": 1,
        "source": "expert",
        "frame_stack": K,
        "env_config": {"obs_height": H, "obs_width": W},
    }
    return demo_format.DemoSet.from_episodes(episodes, metadata)


ADD = jax.jit(R.add)
GATHER = jax.jit(R.gather, static_argnames=("n_step", "one_step_too"))
SAMPLE = jax.jit(R.sample, static_argnames=("batch_size", "mode", "n_step", "one_step_too"))
UPDATE = jax.jit(R.update_priorities)


@partial(jax.jit, static_argnames=("batches", "batch_size", "mode", "n_step"))
def sample_many(key, state, demos, batches, batch_size, mode, demo_share=0.0, beta=0.4, n_step=1):
    keys = jax.random.split(key, batches)
    one = lambda k: R.sample(k, state, demos, batch_size, mode, demo_share, 0.9, n_step, beta)
    return jax.vmap(one)(keys)


def cfg(capacity=60, num_envs=3, **kw):
    return R.ReplayConfig(capacity=capacity, num_envs=num_envs, obs_height=H, obs_width=W, frame_stack=K, **kw)


@pytest.fixture(scope="module")
def rec():
    return fake_rollout(3, 50, seed=0)


@pytest.fixture(scope="module")
def demoset():
    return make_demoset([3, 1, 5, 2, 4], terminated_last=[True, False, True, False, True])


@pytest.fixture(scope="module")
def demos(demoset):
    return R.demo_store_from(demoset, cfg())


def check_transitions(state, demos, rec, envs, ts, n_step=1, gamma=0.9):
    batch = GATHER(state, demos, np.zeros(len(ts), bool), np.asarray(envs), np.asarray(ts), gamma, n_step)
    count = int(state.count)
    for b, (e, t) in enumerate(zip(envs, ts)):
        np.testing.assert_array_equal(batch.obs[b], rec["obs"][t, e], err_msg=f"obs env {e} t {t}")
        ret, disc, k, nxt = reference_n_step(rec, e, t, count, n_step, gamma)
        np.testing.assert_array_equal(batch.next_obs[b], nxt, err_msg=f"next_obs env {e} t {t}")
        assert int(batch.action[b]) == rec["action"][t, e] and int(batch.steps[b]) == k
        np.testing.assert_allclose([batch.reward[b], batch.discount[b]], [ret, disc], rtol=1e-5, atol=1e-6)


# --- layout and stacks --------------------------------------------------------------------
def test_stacks_rebuild_every_transition_and_repeat_the_first_frame(rec):
    state = fill(cfg(capacity=150, frame_capacity=200), rec)
    assert np.all(np.asarray(R.valid_mask(state))[:, :50]) and int(R.num_valid(state)) == 150
    envs, ts = np.meshgrid(np.arange(3), np.arange(50), indexing="ij")
    check_transitions(state, R.demo_store_from(None, state.config), rec, envs.ravel(), ts.ravel())
    # episode starts: every frame of the stack is the episode's first frame
    starts = [(e, t + 1) for e in range(3) for t in range(49) if rec["terminated"][t, e] | rec["truncated"][t, e]]
    assert len(starts) > 10
    batch = GATHER(
        state,
        R.demo_store_from(None, state.config),
        np.zeros(len(starts), bool),
        np.array([s[0] for s in starts]),
        np.array([s[1] for s in starts]),
        0.9,
        1,
    )
    obs = np.asarray(batch.obs)
    assert all(np.array_equal(obs[..., k], obs[..., 0]) for k in range(K))


def test_matches_the_real_environment_across_auto_resets():
    env = LaneChangeEnv()
    params = env.default_params.replace(max_steps=jnp.asarray(8, jnp.int32), goal_distance=jnp.float32(34.0))
    n, steps = 3, 40
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    obs, st = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(jax.random.key(0), n), params)
    rec = {k: [] for k in ("obs", "final", "next", "reward", "terminated", "truncated", "action")}
    key = jax.random.key(1)
    for _ in range(steps):
        key, ka, ks = jax.random.split(key, 3)
        action = jax.random.randint(ka, (n,), 0, env.num_actions)
        nxt, st, reward, term, trunc, info = step(jax.random.split(ks, n), st, action, params)
        for k, v in zip(rec, (obs, info["final_observation"], nxt, reward, term, trunc, action)):
            rec[k].append(np.asarray(v))
        obs = nxt
    rec = {k: np.stack(v) for k, v in rec.items()}
    assert rec["terminated"].sum() >= 3 and rec["truncated"].sum() >= 3  # both kinds of ends, auto-resets
    # Where the episode goes on, final_observation should be the returned obs; under jit the
    # env's two renders of the frame differ by float rounding (<= 1 grey level). The buffer
    # keeps the returned obs there (what the agent acts on) and final_observation at ends.
    going_on = ~(rec["terminated"] | rec["truncated"])
    assert np.abs(rec["final"][going_on].astype(int) - rec["next"][going_on]).max() <= 1
    c = R.ReplayConfig(capacity=n * steps, num_envs=n, frame_capacity=64)
    empty = R.demo_store_from(None, c)
    state = fill(c, rec)
    envs, ts = np.meshgrid(np.arange(n), np.arange(steps), indexing="ij")
    assert np.asarray(R.valid_mask(state)).all()
    check_transitions(state, empty, rec, envs.ravel(), ts.ravel(), n_step=3)
    # the same data through a small ring: only the last 16 per env survive, all still exact
    small = fill(R.ReplayConfig(capacity=n * 16, num_envs=n), rec)
    np.testing.assert_array_equal(np.asarray(small.valid_from), [steps - 16] * n)
    envs, ts = np.meshgrid(np.arange(n), np.arange(steps - 16, steps), indexing="ij")
    check_transitions(small, empty, rec, envs.ravel(), ts.ravel(), n_step=2)


def test_wrap_around_invalidates_old_transitions_and_never_returns_them(rec):
    state = fill(cfg(capacity=30), rec)  # T = 10 per env, 50 steps: 40 evicted per env
    valid = brute_valid(state, 50)
    assert valid[:, :40].sum() == 0 and valid[:, 40:].all()
    np.testing.assert_array_equal(np.asarray(state.valid_from), [40, 40, 40])
    empty = R.demo_store_from(None, state.config)
    for mode in R.MODES:
        b = sample_many(jax.random.key(3), state, empty, 20, 32, mode)
        env, idx = np.asarray(b.env).ravel(), np.asarray(b.index).ravel()
        assert np.all(valid[env, idx]), mode
        check_transitions(state, empty, rec, env[:64], idx[:64])
        np.testing.assert_array_equal(np.asarray(b.obs).reshape(-1, H, W, K)[:64], rec["obs"][idx[:64], env[:64]])


def test_short_episodes_exhaust_the_frame_ring_first_and_lose_their_priority():
    rec = fake_rollout(2, 60, seed=4, p_end=0.6)  # mostly 1-2 step episodes: ~1.6 frames per step
    state = fill(cfg(capacity=40, num_envs=2, frame_capacity=K + 12), rec)
    valid = brute_valid(state, 60)
    mask = np.asarray(R.valid_mask(state))
    t_of_slot = np.asarray(R.slot_to_transition(state, jnp.arange(20)))
    assert 0 < valid.sum() < 40  # the frame ring, not the transition ring, set the limit
    np.testing.assert_array_equal(mask, valid[:, t_of_slot])
    leaves = np.asarray(tree_get(state.agent_tree, jnp.arange(40))).reshape(2, 20)
    np.testing.assert_array_equal(leaves > 0, mask)
    empty = R.demo_store_from(None, state.config)
    for mode in R.MODES:
        b = sample_many(jax.random.key(5), state, empty, 20, 32, mode)
        env, idx = np.asarray(b.env).ravel(), np.asarray(b.index).ravel()
        assert np.all(valid[env, idx]), mode
    envs, ts = np.nonzero(valid)
    check_transitions(state, empty, rec, envs, ts, n_step=2)


# --- demos ---------------------------------------------------------------------------------
def test_demo_store_rebuilds_the_demoset_observations(demoset, demos):
    d = demoset.num_transitions
    assert demos.size == d and demos.frames.shape == (d + 5, H, W)
    state = R.init(cfg(), jnp.zeros((3, H, W, K), jnp.uint8), demos)
    b = GATHER(state, demos, np.ones(d, bool), np.zeros(d, int), np.arange(d), 0.9, 1)
    np.testing.assert_array_equal(b.obs, demoset.observations())
    np.testing.assert_array_equal(b.next_obs, demoset.observations(next_obs=True))
    np.testing.assert_array_equal(b.action, demoset.actions)
    np.testing.assert_array_equal(b.discount, np.where(demoset.terminated, 0.0, np.float32(0.9)))
    assert bool(b.is_demo.all())


def test_demos_survive_agent_wrap_around(rec, demoset, demos):
    state = fill(cfg(capacity=15), rec, demos)  # T = 5: wrapped ten times
    for mode in ("uniform", "ratio", "prioritized"):
        b = sample_many(jax.random.key(7), state, demos, 20, 32, mode, 0.5)
        is_demo = np.asarray(b.is_demo).ravel()
        idx = np.asarray(b.index).ravel()[is_demo]
        assert is_demo.sum() > 50, mode
        np.testing.assert_array_equal(np.asarray(b.obs).reshape(-1, H, W, K)[is_demo], demoset.observations()[idx])
        np.testing.assert_array_equal(
            np.asarray(b.next_obs).reshape(-1, H, W, K)[is_demo], demoset.observations(next_obs=True)[idx]
        )


def test_empty_demo_store_is_vanilla_d3qn(rec):
    c = cfg()
    empty = R.demo_store_from(None, c)
    assert empty.size == 0
    state = fill(c, rec, empty)
    for mode in R.MODES:
        b = sample_many(jax.random.key(8), state, empty, 20, 32, mode, 0.5)
        assert not bool(b.is_demo.any()), mode


def test_teacher_labels_travel_with_their_transitions(rec, demos):
    """A label stored with transition t comes back with it (after wrap-around too); a
    demo's label is its own action; an add without labels stores -1 (none)."""
    c = cfg(capacity=30)  # 10 per env: the 50 steps wrap around
    labels = (rec["action"] * 7 + np.arange(rec["action"].shape[0])[:, None]) % 5  # (steps, N), not the action
    state = R.init(c, jnp.asarray(rec["obs"][0]), demos)
    unlabelled = R.init(c, jnp.asarray(rec["obs"][0]), demos)
    for t in range(rec["obs"].shape[0]):
        fields = (
            rec["action"][t],
            rec["reward"][t],
            rec["terminated"][t],
            rec["truncated"][t],
            rec["final"][t],
            rec["next"][t],
        )
        state = ADD(state, *fields, jnp.asarray(labels[t], jnp.int32))
        unlabelled = ADD(unlabelled, *fields)
    chex.assert_shape(state.teacher_action, (3, 10))
    envs, ts = np.array([0, 1, 2, 2]), np.array([40, 45, 49, 41])
    batch = GATHER(state, demos, np.zeros(4, bool), envs, ts)
    np.testing.assert_array_equal(batch.teacher_action, labels[ts, envs])
    assert (np.asarray(GATHER(unlabelled, demos, np.zeros(4, bool), envs, ts).teacher_action) == -1).all()
    demo_batch = GATHER(state, demos, np.ones(3, bool), np.zeros(3, int), np.array([0, 4, 14]))
    np.testing.assert_array_equal(demo_batch.teacher_action, np.asarray(demos.action)[[0, 4, 14]])
    with pytest.raises(ValueError, match="teacher_action"):
        R.add(state, *fields, jnp.zeros((2,), jnp.int32))


def test_only_demos_before_the_first_add(demos):
    state = R.init(cfg(), jnp.zeros((3, H, W, K), jnp.uint8), demos)
    for mode in R.MODES:
        b = SAMPLE(jax.random.key(0), state, demos, 16, mode, 0.25)
        assert bool(b.is_demo.all()), mode


# --- sampling distributions --------------------------------------------------------------
def test_ratio_mode_takes_the_demo_share(rec, demos):
    state = fill(cfg(), rec, demos)
    b = sample_many(jax.random.key(1), state, demos, 400, 64, "ratio", 0.25)
    np.testing.assert_array_equal(np.asarray(b.is_demo).sum(1), 16)  # 0.25 * 64: exact, fixed positions
    assert bool(b.is_demo[:, :16].all()) and not bool(b.is_demo[:, 16:].any())
    b = sample_many(jax.random.key(2), state, demos, 400, 64, "ratio", 0.1)  # 6.4 per batch
    per_batch = np.asarray(b.is_demo).sum(1)
    assert set(per_batch) == {6, 7}
    mean = per_batch.mean() / 64  # each batch's count is 6 + Bernoulli(0.4): sd of the mean 0.49 / 64 / 20
    assert abs(mean - 0.1) < 5 * 0.49 / 64 / 20


def test_uniform_mode_is_proportional_to_pool_sizes(rec, demos):
    state = fill(cfg(capacity=30), rec, demos)  # 30 agent transitions, 15 demos
    b = sample_many(jax.random.key(4), state, demos, 400, 64, "uniform", 0.9)  # share is ignored
    is_demo = np.asarray(b.is_demo).ravel()
    n = is_demo.size
    p = 15 / 45
    assert abs(is_demo.mean() - p) < 5 * np.sqrt(p * (1 - p) / n)
    # and each of the 45 items equally likely
    idx, env = np.asarray(b.index).ravel(), np.asarray(b.env).ravel()
    keys = np.where(is_demo, idx, 100 + 100 * env + idx)
    _, counts = np.unique(keys, return_counts=True)
    assert counts.size == 45
    assert stats.chisquare(counts).pvalue > 1e-4


@pytest.mark.parametrize("mode", ["ratio", "uniform"])
def test_demo_limit_keeps_to_the_first_demos(rec, demos, mode):
    """demo_limit = 9 (the first three demo episodes: 3 + 1 + 5) never draws demo 9 or
    later, draws each of the nine; demo_limit = 0 draws no demo at all."""
    state = fill(cfg(capacity=30), rec, demos)
    draw = jax.jit(
        jax.vmap(lambda k, lim: R.sample(k, state, demos, 64, mode, 0.5, 0.9, demo_limit=lim), in_axes=(0, None))
    )
    b = draw(jax.random.split(jax.random.key(7), 200), 9)
    demo_idx = np.asarray(b.index)[np.asarray(b.is_demo)]
    assert set(demo_idx.tolist()) == set(range(9))
    if mode == "uniform":  # 9 of 39 items are demos
        p, n = 9 / 39, b.is_demo.size
        assert abs(float(b.is_demo.mean()) - p) < 5 * np.sqrt(p * (1 - p) / n)
    b = draw(jax.random.split(jax.random.key(8), 20), 0)
    assert not bool(b.is_demo.any())
    with pytest.raises(ValueError, match="demo_limit is for modes"):
        R.sample(
            jax.random.key(0),
            fill(cfg(capacity=30, prioritized=True), rec, demos),
            demos,
            8,
            "prioritized",
            0.5,
            demo_limit=3,
        )


def test_prioritized_sampling_follows_the_priorities(rec, demos):
    state = fill(cfg(capacity=30), rec, demos)
    envs, ts = np.meshgrid(np.arange(3), np.arange(40, 50), indexing="ij")
    rng = np.random.default_rng(0)
    td_agent = rng.uniform(0.1, 3.0, 30).astype(np.float32)
    td_demo = rng.uniform(0.1, 3.0, 15).astype(np.float32)
    is_demo = np.r_[np.zeros(30, bool), np.ones(15, bool)]
    state = UPDATE(
        state,
        is_demo,
        np.r_[envs.ravel(), np.zeros(15, int)],
        np.r_[ts.ravel(), np.arange(15)],
        np.r_[td_agent, td_demo],
        0.7,
        0.001,
        1.0,
    )
    share = 0.3
    b = sample_many(jax.random.key(9), state, demos, 400, 64, "prioritized", share)
    demo = np.asarray(b.is_demo).ravel()
    idx, env = np.asarray(b.index).ravel(), np.asarray(b.env).ravel()
    p_demo = (td_demo.astype(np.float64) + 1.0) ** 0.7
    p_agent = (td_agent.astype(np.float64) + 0.001) ** 0.7
    expect_demo = demo.sum() * p_demo / p_demo.sum()
    expect_agent = (~demo).sum() * p_agent / p_agent.sum()
    got_demo = np.bincount(idx[demo], minlength=15)
    got_agent = np.bincount(env[~demo] * 10 + idx[~demo] - 40, minlength=30)
    assert stats.chisquare(got_demo, expect_demo).pvalue > 1e-4
    assert stats.chisquare(got_agent, expect_agent).pvalue > 1e-4
    assert abs(demo.mean() - share) < 0.01  # 19.2 per batch: 19 + Bernoulli(0.2)


def test_importance_weights_on_a_hand_example():
    # 2 demos with priorities 1 and 3, 2 agent transitions with 2 and 2 (alpha = 1, no eps)
    demoset = make_demoset([2])
    c = R.ReplayConfig(capacity=4, num_envs=1, obs_height=H, obs_width=W, frame_stack=K)
    demos = R.demo_store_from(demoset, c)
    rec = fake_rollout(1, 2, seed=3, p_end=0.0)
    state = fill(c, rec, demos)
    state = UPDATE(
        state,
        np.array([True, True, False, False]),
        np.zeros(4, int),
        np.array([0, 1, 0, 1]),
        np.array([1.0, -3.0, 2.0, 2.0], np.float32),
        1.0,
        0.0,
        0.0,
    )
    np.testing.assert_allclose(R.natural_demo_share(state), 0.5)
    # share 0.5: P = 0.5 * [1/4, 3/4] for demos, 0.5 * [1/2, 1/2] for agent; M = 4
    prob = {(True, 0): 0.125, (True, 1): 0.375, (False, 0): 0.25, (False, 1): 0.25}
    for beta in (1.0, 0.5):
        b = SAMPLE(jax.random.key(0), state, demos, 64, "prioritized", 0.5, 0.9, 1, beta)
        items = list(zip(np.asarray(b.is_demo).tolist(), np.asarray(b.index).tolist()))
        assert set(items) == set(prob)  # all four drawn in 64
        raw = np.array([(4 * prob[i]) ** -beta for i in items])
        np.testing.assert_allclose(b.weight, raw / raw.max(), rtol=1e-5)
        hand = {(True, 0): 1.0, (True, 1): (1 / 3) ** beta, (False, 0): 0.5**beta, (False, 1): 0.5**beta}
        np.testing.assert_allclose(b.weight, [hand[i] for i in items], rtol=1e-5)
    for mode in ("uniform", "ratio"):
        assert bool(jnp.all(SAMPLE(jax.random.key(0), state, demos, 8, mode, 0.5).weight == 1.0))


def test_zero_priority_items_are_never_sampled(rec, demos):
    # 1) the sum tree alone. With these leaves the float32 root rounds up, so a naive
    # descent (right whenever v >= left) at u just below 1 lands on the zero leaf 3.
    def naive(tree, u):
        v, node = u * tree[1], jnp.ones(u.shape, jnp.int32)
        for _ in range(tree_depth(tree)):
            go = v >= tree[2 * node]
            v, node = jnp.where(go, v - tree[2 * node], v), 2 * node + go
        return node - tree.shape[0] // 2

    top = np.nextafter(np.float32(1), np.float32(0))
    tree = tree_from_leaves(jnp.array([602.1920166015625, 0.0012254009488970041, 2366.34375, 0.0]))
    assert int(naive(tree, jnp.array([top]))[0]) == 3
    assert int(tree_sample(tree, jnp.array([top]))[0]) == 2
    rng = np.random.default_rng(0)
    for _ in range(20):  # wide dynamic range, most leaves zero, u dense near 1
        leaves = np.where(rng.random(64) < 0.6, 0, 10.0 ** rng.uniform(-8, 8, 64)).astype(np.float32)
        u = np.minimum(np.r_[rng.random(500), 1 - rng.random(500) * 1e-6, top], top).astype(np.float32)
        picked = np.asarray(jax.jit(tree_sample)(tree_from_leaves(jnp.asarray(leaves)), jnp.asarray(u)))
        assert np.all(leaves[picked] > 0)
    # 2) through the buffer: zero priorities (td = 0, eps = 0) next to huge ones
    state = fill(cfg(capacity=30), rec, demos)
    envs, ts = np.meshgrid(np.arange(3), np.arange(40, 50), indexing="ij")
    td = np.where(np.arange(30) % 3 == 0, 1e7, 0.0).astype(np.float32)
    state = UPDATE(state, np.zeros(30, bool), envs.ravel(), ts.ravel(), td, 1.0, 0.0, 1.0)
    state = UPDATE(
        state,
        np.ones(15, bool),
        np.zeros(15, int),
        np.arange(15),
        np.where(np.arange(15) < 2, 1e-6, 0.0).astype(np.float32),
        1.0,
        0.0,
        0.0,
    )
    b = sample_many(jax.random.key(11), state, demos, 400, 64, "prioritized", 0.5)
    demo, idx, env = np.asarray(b.is_demo).ravel(), np.asarray(b.index).ravel(), np.asarray(b.env).ravel()
    assert set(idx[demo]) <= {0, 1}
    assert np.all((env[~demo] * 10 + idx[~demo] - 40) % 3 == 0)
    assert np.all(np.isfinite(b.weight)) and np.all(np.asarray(b.weight) > 0)


def test_sum_tree_updates_stay_consistent_with_repeated_indices():
    tree = tree_from_leaves(jnp.arange(1.0, 11.0))
    tree = tree_set(tree, jnp.array([3, 3, 7, 0]), jnp.array([5.0, 5.0, 0.0, 2.5]))
    tree = tree_set(tree, jnp.array([1, 2, 2]), jnp.array([9.0, 1.0, 1.0]), jnp.array([True, False, False]))
    leaves = np.arange(1.0, 17.0) * (np.arange(16) < 10)
    leaves[[3, 7, 0, 1]] = [5.0, 0.0, 2.5, 9.0]
    np.testing.assert_array_equal(tree, tree_from_leaves(jnp.asarray(leaves)))


def test_update_priorities_skips_transitions_overwritten_since_sampling(rec):
    c = cfg(capacity=30)
    state = fill(c, rec, upto=45)  # T = 10; transitions 35 .. 44 stored
    stale = UPDATE(state, np.array([False]), np.array([0]), np.array([35]), np.array([50.0], np.float32), 1.0, 0.0, 1.0)
    state = fill(c, rec, upto=46)  # transition 35 of each env overwritten by 45
    after = UPDATE(state, np.array([False]), np.array([0]), np.array([35]), np.array([50.0], np.float32), 1.0, 0.0, 1.0)
    np.testing.assert_array_equal(after.agent_tree, state.agent_tree)  # skipped: 45 keeps the max priority
    assert float(after.max_priority) == 1.0 and float(stale.max_priority) == 50.0
    np.testing.assert_allclose(tree_get(stale.agent_tree, jnp.array([5])), 50.0)  # env 0, slot 35 % 10
    # new transitions come in at the max priority seen so far
    grown = ADD(stale, *[rec[k][45] for k in ("action", "reward", "terminated", "truncated", "final", "next")])
    np.testing.assert_allclose(tree_get(grown.agent_tree, jnp.array([5, 15, 25])), 50.0)


# --- n-step returns ------------------------------------------------------------------------
@pytest.mark.parametrize("terminated", [True, False])
def test_n_step_return_and_discount_on_a_hand_episode(terminated):
    # one env: an episode of 4 steps with rewards 1, 2, 3, 4, then two steps of the next
    rec = fake_rollout(1, 6, seed=2, p_end=0.0)
    rec["reward"][:, 0] = [1, 2, 3, 4, 10, 20]
    rec["terminated"][:, 0] = [False, False, False, terminated, False, False]
    rec["truncated"][:, 0] = [False, False, False, not terminated, False, False]
    rng = np.random.default_rng(9)
    reset = np.repeat(frame_with_id(999, rng)[..., None], K, -1)
    rec["next"][3, 0] = reset
    rec["obs"][4, 0] = reset
    rec["final"][4, 0] = np.concatenate([reset[..., 1:], rec["final"][4, 0][..., -1:]], -1)
    rec["next"][4, 0] = rec["obs"][5, 0] = rec["final"][4, 0]
    rec["final"][5, 0] = np.concatenate([rec["final"][4, 0][..., 1:], rec["final"][5, 0][..., -1:]], -1)
    rec["next"][5, 0] = rec["final"][5, 0]
    c = R.ReplayConfig(capacity=8, num_envs=1, obs_height=H, obs_width=W, frame_stack=K)
    state = fill(c, rec)
    g = 0.5
    b = GATHER(state, R.demo_store_from(None, c), np.zeros(6, bool), np.zeros(6, int), np.arange(6), g, 3, True)
    end = 0.0 if terminated else 1.0
    np.testing.assert_allclose(b.reward, [1 + 2 * g + 3 * g**2, 2 + 3 * g + 4 * g**2, 3 + 4 * g, 4, 10 + 20 * g, 20])
    np.testing.assert_allclose(b.discount, [g**3, end * g**3, end * g**2, end * g, g**2, g])  # last two: newest data
    np.testing.assert_array_equal(b.steps, [3, 3, 2, 1, 2, 1])
    for t, k in enumerate([3, 3, 2, 1, 2, 1]):
        np.testing.assert_array_equal(b.next_obs[t], rec["final"][t + k - 1, 0])
        np.testing.assert_array_equal(b.next_obs_1[t], rec["final"][t, 0])
    np.testing.assert_allclose(b.reward_1, [1, 2, 3, 4, 10, 20])
    np.testing.assert_allclose(b.discount_1, [g, g, g, 0.0 if terminated else g, g, g])
    # the same episode as a demo
    demoset = make_demoset([4], terminated_last=[terminated])
    demoset = demo_format.DemoSet(**{**demoset.__dict__, "rewards": np.array([1, 2, 3, 4], np.float32)})
    demos = R.demo_store_from(demoset, c)
    state = R.init(c, jnp.asarray(rec["obs"][0]), demos)
    b = GATHER(state, demos, np.ones(4, bool), np.zeros(4, int), np.arange(4), g, 3)
    np.testing.assert_allclose(b.reward, [1 + 2 * g + 3 * g**2, 2 + 3 * g + 4 * g**2, 3 + 4 * g, 4])
    np.testing.assert_allclose(b.discount, [g**3, end * g**3, end * g**2, end * g])
    obs = demoset.observations(next_obs=True)
    np.testing.assert_array_equal(b.next_obs, obs[[2, 3, 3, 3]])


def test_sampled_n_step_batches_match_the_reference(rec, demos):
    state = fill(cfg(capacity=30), rec, demos)
    b = SAMPLE(jax.random.key(2), state, demos, 64, "uniform", 0.0, 0.9, 3)
    agent = ~np.asarray(b.is_demo)
    check_transitions(state, demos, rec, np.asarray(b.env)[agent], np.asarray(b.index)[agent], n_step=3, gamma=0.9)
    ref = GATHER(state, demos, b.is_demo, b.env, b.index, 0.9, 3)
    chex.assert_trees_all_equal(ref.replace(weight=b.weight), b)


# --- sweeps, shapes, tracing ---------------------------------------------------------------
def test_vmap_over_demo_share_in_one_jitted_call(rec, demos):
    state = fill(cfg(), rec, demos)

    @jax.jit
    def both(key, share):
        return jax.vmap(lambda s: R.sample(key, state, demos, 32, "ratio", s))(share)

    b = both(jax.random.key(0), jnp.array([0.0, 0.5]))
    np.testing.assert_array_equal(np.asarray(b.is_demo).sum(1), [0, 16])
    one = lambda s, beta: R.sample(jax.random.key(0), state, demos, 32, "prioritized", s, 0.99, 2, beta)
    pb = jax.jit(jax.vmap(one))
    b = pb(jnp.array([0.0, 0.5]), jnp.array([0.4, 1.0]))
    np.testing.assert_array_equal(np.asarray(b.is_demo).sum(1), [0, 16])


def test_shapes_and_dtypes(rec, demos):
    state = fill(cfg(), rec, demos)
    chex.assert_shape(state.frames, (3, state.config.frames_per_env, H, W))
    chex.assert_type(
        [state.frames, state.action, state.reward, state.terminated], [jnp.uint8, jnp.int32, jnp.float32, jnp.bool_]
    )
    for mode in R.MODES:
        b = SAMPLE(jax.random.key(0), state, demos, 16, mode, 0.25, 0.99, 2, 0.4, True)
        chex.assert_shape([b.obs, b.next_obs, b.next_obs_1], (16, H, W, K))
        chex.assert_shape([b.action, b.reward, b.discount, b.is_demo, b.weight, b.env, b.index, b.steps], (16,))
        chex.assert_type(
            [b.obs, b.next_obs, b.action, b.reward, b.discount, b.is_demo, b.weight, b.index],
            [jnp.uint8, jnp.uint8, jnp.int32, jnp.float32, jnp.float32, jnp.bool_, jnp.float32, jnp.int32],
        )
        chex.assert_tree_all_finite([b.reward, b.discount, b.weight])


def test_jitted_add_and_sample_never_retrace(rec, demos):
    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, key, t):
        pick = lambda k: jnp.asarray(rec[k])[t]
        fields = [pick(k) for k in ("action", "reward", "terminated", "truncated", "final", "next")]
        state = R.add(state, *fields)
        batch = R.sample(key, state, demos, 8, "prioritized", 0.25, 0.99, 3, 0.4)
        return R.update_priorities(state, batch.is_demo, batch.env, batch.index, batch.reward, 0.6), batch

    state = R.init(cfg(), jnp.asarray(rec["obs"][0]), demos)
    for t in range(12):
        state, _ = step(state, jax.random.key(t), t)
    assert int(state.count) == 12


def test_bytes_per_stored_transition_at_45x80():
    for prioritized in (True, False):
        c = R.ReplayConfig(capacity=1_000_000, num_envs=16, prioritized=prioritized)
        assert R.bytes_per_transition(c) <= 4096  # about one 3600-byte frame, plus 18 B of fields and the tree
        assert R.bytes_per_transition(c) >= 1.1 * 45 * 80


def test_bad_config_and_inputs_name_the_field(rec, demoset):
    for kw, field in [
        ({"capacity": 0}, "capacity"),
        ({"capacity": 2, "num_envs": 3}, "capacity"),
        ({"obs_height": 0}, "obs_height"),
        ({"frame_stack": 2.5}, "frame_stack"),
        ({"frame_capacity": K + 2}, "frame_capacity"),
        ({"prioritized": 1}, "prioritized"),
    ]:
        with pytest.raises(ValueError, match=field):
            R.ReplayConfig(**{"obs_height": H, "obs_width": W, **kw})
    c = cfg()
    with pytest.raises(ValueError, match="first_obs"):
        R.init(c, jnp.zeros((2, H, W, K), jnp.uint8))
    state = R.init(c, jnp.asarray(rec["obs"][0]))
    with pytest.raises(ValueError, match="final_obs"):
        R.add(
            state,
            rec["action"][0],
            rec["reward"][0],
            rec["terminated"][0],
            rec["truncated"][0],
            rec["final"][0][..., :2],
            rec["next"][0],
        )
    with pytest.raises(ValueError, match="reward"):
        R.add(
            state,
            rec["action"][0],
            rec["reward"][0][:2],
            rec["terminated"][0],
            rec["truncated"][0],
            rec["final"][0],
            rec["next"][0],
        )
    empty = R.demo_store_from(None, c)
    with pytest.raises(ValueError, match="mode"):
        R.sample(jax.random.key(0), state, empty, 8, "greedy")
    with pytest.raises(ValueError, match="n_step"):
        R.sample(jax.random.key(0), state, empty, 8, "uniform", n_step=0)
    with pytest.raises(ValueError, match="same DemoStore"):
        R.sample(jax.random.key(0), state, R.demo_store_from(demoset, c), 8, "uniform")
    plain = R.init(cfg(prioritized=False), jnp.asarray(rec["obs"][0]))
    with pytest.raises(ValueError, match="prioritized"):
        R.sample(jax.random.key(0), plain, empty, 8, "prioritized")
    with pytest.raises(ValueError, match="obs_height"):
        R.demo_store_from(demoset, R.ReplayConfig(obs_height=H + 1, obs_width=W))
    with pytest.raises(ValueError, match="frame_stack"):
        R.demo_store_from(demoset, R.ReplayConfig(obs_height=H, obs_width=W, frame_stack=2))
