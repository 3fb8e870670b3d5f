"""d3qn_dagger: the scripted expert labels the agent's own transitions as they are collected."""

import os

import jax
import numpy as np
import pytest

from jaxlc.config import load_config
from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.demos.generate import generate_demos
from jaxlc.harness.sweep import build_sweep, run_members

SMOKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "smoke.toml")


@pytest.fixture(scope="module")
def demo_set():
    cfg = load_config(SMOKE)
    return generate_demos(cfg.make_env(), cfg.env_params(), jax.random.PRNGKey(1), 2)


def smoke(methods: str, *extra: str):
    return load_config(
        SMOKE,
        [f"run.methods={methods}", "run.seeds=1", "hyper.teacher_margin_weight=0.5", "demos.observe_steps=1", *extra],
    )


def test_only_d3qn_dagger_gets_the_teacher_loss(demo_set):
    cfg = smoke('["d3qn_dagger", "d3qn_demo", "d3qn"]')
    sweep = build_sweep(cfg, demo_set)
    assert sweep.program.agent.teacher_margin
    weights = dict(zip([m for m, _ in sweep.members], np.asarray(sweep.hyper.d3qn.teacher_margin_weight)))
    shares = dict(zip([m for m, _ in sweep.members], np.asarray(sweep.hyper.demo_share)))
    assert weights == {"d3qn_dagger": 0.5, "d3qn_demo": 0.0, "d3qn": 0.0}
    assert shares == {"d3qn_dagger": cfg.replay.demo_share, "d3qn_demo": cfg.replay.demo_share, "d3qn": 0.0}
    # The teacher watches as long as the demonstrator does, and never hesitates.
    assert (np.asarray(sweep.hyper.teacher.observe_steps) == 1).all()
    assert (np.asarray(sweep.hyper.teacher.hesitation) == 0).all()
    # [teacher] sets its gap acceptance; bad values name their key.
    strict = build_sweep(smoke('["d3qn_dagger"]', "teacher.min_ttc=4.5", "teacher.rear_margin=6"), demo_set)
    assert float(strict.hyper.teacher.min_ttc[0]) == 4.5 and float(strict.hyper.teacher.rear_margin[0]) == 6.0
    assert float(strict.hyper.teacher.front_margin[0]) == ExpertParams.default().front_margin
    with pytest.raises(ValueError, match="teacher.headway"):
        smoke('["d3qn_dagger"]', "teacher.headway=-1")
    # Without d3qn_dagger the program has no teacher at all (the paper's methods alone).
    assert not build_sweep(smoke('["d3qn_demo", "d3qn"]'), demo_set).program.agent.teacher_margin
    with pytest.raises(ValueError, match="d3qn_dagger need demonstrations"):
        build_sweep(smoke('["d3qn_dagger"]'), None)


def test_each_transition_is_labelled_with_the_experts_action_in_its_state(demo_set):
    cfg = smoke('["d3qn_dagger"]')
    sweep = build_sweep(cfg, demo_set)
    state = sweep.init()
    env = sweep.program.env
    teacher = ExpertParams.default(observe_steps=1)
    label = jax.jit(jax.vmap(jax.vmap(lambda s: expert_action(s, env.config, teacher))))
    want = []
    for _ in range(12):  # one vector step at a time: the label is the expert's on the state acted in
        want.append(np.asarray(label(state.env_state)))
        state, _ = run_members(state, sweep.hyper, sweep.env_params, sweep.demos, sweep.program, False, 1)
    got = np.asarray(state.buffer.teacher_action)[:, :, :12]  # (members, N, T): slots 0..11
    np.testing.assert_array_equal(got, np.stack(want, axis=-1))
    assert (got[..., 0] != 4).all()  # observe_steps = 1: no lane change in an episode's first decision
    # A program without the teacher stores no labels.
    plain = build_sweep(smoke('["d3qn_demo"]'), demo_set)
    s, _ = run_members(plain.init(), plain.hyper, plain.env_params, plain.demos, plain.program, False, 3)
    assert (np.asarray(s.buffer.teacher_action) == -1).all()


def test_the_teacher_baseline_is_the_labelling_expert_on_the_same_scenarios():
    """eval.baselines' "teacher" is Config.teacher_params as a policy: the smoke config's
    (no first decisions' wait, no far lane) is the named expert, episode for episode."""
    from jaxlc.evaluation import heldout as ev

    cfg = load_config("smoke")
    env, params = cfg.make_env(), cfg.env_params()
    keys = ev.stack_keys(cfg.eval.scenario_seed, [0, 1])
    names = ("expert", "teacher")

    def rows(outcomes):  # the (P, S, E) outcomes as one EpisodeOutcomes per policy
        by_name = ev.split_policies(jax.tree.map(np.asarray, outcomes), names)[0]
        return [by_name[name] for name in names]

    named, teacher = rows(ev.evaluate_policies(env, params, keys, 6, names, cfg.teacher_params()))
    np.testing.assert_array_equal(teacher.length, named.length)
    np.testing.assert_array_equal(teacher.success, named.success)
    assert teacher.success.any()
    # A faster speed plan is a different teacher (the same program: the plan is traced). On the
    # smoke road the default plan already cruises at the ego's slowest speed (120 m / 40 s is
    # under 20 km/h), so only a faster one differs.
    compiled = ev.policies_program._cache_size()
    fast = load_config("smoke", ["demos.cruise_time=10"]).teacher_params()
    _, faster = rows(ev.evaluate_policies(env, params, keys, 6, names, fast))
    assert faster.ego_speed.mean() > teacher.ego_speed.mean()
    assert ev.policies_program._cache_size() == compiled
    assert load_config("smoke", ["eval.baselines=['teacher']"]).eval.baselines == ("teacher",)
