import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import jit_long_running

from jaxlc import actions
from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.evaluation.heldout import evaluate_policies

RULES = ("expert", "human_like", "expert_far_lane")


@pytest.fixture(scope="module")
def outcomes(env, rule_params):
    """The three rules' outcomes on the 0-60 km/h task they are built for (on the paper's 20-50
    km/h the planning demonstrator replaces them: tests/test_planner.py), on the same scenarios,
    all three in one compiled program per episode count."""
    played = {}

    def run(name, episodes):
        if episodes not in played:
            keys = jax.random.split(jax.random.key(123), 1)
            play = jit_long_running(lambda k: evaluate_policies(env, rule_params, k, episodes, RULES))
            played[episodes] = jax.tree.map(np.asarray, play(keys))
        return jax.tree.map(lambda x: x[RULES.index(name), 0], played[episodes])

    return run


# The fast tier plays 64 episodes per policy; the slow tier the 256 of these claims.
EPISODES = pytest.mark.parametrize("episodes", [64, pytest.param(256, marks=pytest.mark.slow)])


@EPISODES
def test_expert_is_safe_and_succeeds(outcomes, episodes):
    out = outcomes("expert", episodes)
    assert out.collision.sum() == 0
    assert out.success.mean() >= 0.95  # 1000-episode figure (benchmarks/policy_baselines.py): >= 97 %


@EPISODES
def test_human_like_expert_is_safe_too(outcomes, episodes):
    out = outcomes("human_like", episodes)
    assert out.collision.sum() == 0
    assert out.success.mean() >= 0.9


def test_expert_is_vmappable_and_only_uses_env_actions(env, params):
    keys = jax.random.split(jax.random.key(0), 32)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    a = jax.jit(jax.vmap(lambda s: expert_action(s, env.config)))(states)
    assert a.dtype == jnp.int32 and a.shape == (32,)
    assert set(np.unique(np.asarray(a))) <= set(range(actions.NUM_ACTIONS))


def test_no_lane_change_command_while_one_is_under_way(env, params):
    _, state = env.reset(jax.random.key(1), params)
    v = state.vehicles
    changing = state.replace(
        vehicles=v.replace(
            target_lane=v.target_lane.at[0].set(1), lane_change_elapsed=v.lane_change_elapsed.at[0].set(0.0)
        )
    )
    far = changing.replace(vehicles=changing.vehicles.replace(x=changing.vehicles.x.at[1:].add(-1e4)))
    assert int(expert_action(far, env.config)) != actions.LANE_RIGHT
    # The same scene with the change finished and an empty road: it goes right at once.
    clear = state.replace(vehicles=v.replace(x=v.x.at[1:].add(-1e4), speed=v.speed.at[1:].set(1.0)))
    assert int(expert_action(clear, env.config)) == actions.LANE_RIGHT


def test_observing_expert_looks_before_its_first_lane_change(env, params, decide):
    _, state = env.reset(jax.random.key(1), params)
    v = state.vehicles
    clear = state.replace(vehicles=v.replace(x=v.x.at[1:].add(-1e4), speed=v.speed.at[1:].set(1.0)))
    watching = ExpertParams.default().replace(observe_steps=jnp.asarray(2, jnp.int32))
    assert int(decide(clear, ExpertParams.default())) == actions.LANE_RIGHT
    assert int(decide(clear, watching)) != actions.LANE_RIGHT
    assert int(decide(clear.replace(step=jnp.asarray(1, jnp.int32)), watching)) != actions.LANE_RIGHT
    assert int(decide(clear.replace(step=jnp.asarray(2, jnp.int32)), watching)) == actions.LANE_RIGHT


def test_expert_waits_for_a_car_alongside(env, params):
    from conftest import clear_traffic, place_vehicle

    _, state = env.reset(jax.random.key(2), params)
    alongside = place_vehicle(clear_traffic(state), 1, x=1.0, lane=1, speed=float(state.vehicles.speed[0]))
    assert int(expert_action(alongside, env.config)) != actions.LANE_RIGHT


def test_human_like_option_changes_decisions(env, params):
    keys = jax.random.split(jax.random.key(3), 256)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    plain = jax.jit(jax.vmap(lambda s: expert_action(s, env.config)))(states)
    human = jax.jit(jax.vmap(lambda s, k: expert_action(s, env.config, ExpertParams.human_like(), k)))(states, keys)
    assert np.mean(np.asarray(plain) != np.asarray(human)) > 0.05


def test_speed_noise_alone_leaves_every_lane_change_decision_alone(env, params):
    """The DART-like demonstrator (demos.speed_noise): random speed commands in place of
    "maintain", the go / no-go of each lane change still the expert's."""
    keys = jax.random.split(jax.random.key(4), 256)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    v = states.vehicles  # past the first decision, at the cruise speed: "maintain" wherever no gap opens
    states = states.replace(
        step=jnp.ones_like(states.step), vehicles=v.replace(desired_speed=v.desired_speed.at[:, 0].set(6.0))
    )
    noisy_expert = ExpertParams.default().replace(speed_noise=jnp.float32(1.0))
    plain = np.asarray(jax.jit(jax.vmap(lambda s: expert_action(s, env.config)))(states))
    noisy = np.asarray(jax.jit(jax.vmap(lambda s, k: expert_action(s, env.config, noisy_expert, k)))(states, keys))
    assert (plain == actions.LANE_RIGHT).any() and (plain == actions.MAINTAIN).any()
    np.testing.assert_array_equal(noisy == actions.LANE_RIGHT, plain == actions.LANE_RIGHT)
    assert set(noisy[plain == actions.MAINTAIN]) <= {actions.ACCELERATE, actions.BRAKE}
    np.testing.assert_array_equal(noisy[plain != actions.MAINTAIN], plain[plain != actions.MAINTAIN])


@pytest.fixture(scope="module")
def decide(env, params):
    """The expert's decision in one state, compiled once for the tests that build states."""
    return jax.jit(lambda s, e: expert_action(s, env.config, e))


def _two_lanes_over(env, params, changing: bool):
    """The ego in lane 0, its target lane 1 empty, and a car 4 m behind in lane 2, 2 m/s
    faster, which (``changing``) has just begun a change into lane 1."""
    from conftest import clear_traffic, place_vehicle

    _, state = env.reset(jax.random.key(2), params)
    state = place_vehicle(clear_traffic(state), 1, x=-4.0, lane=2, speed=float(state.vehicles.speed[0]) + 2.0)
    if changing:
        v = state.vehicles
        state = state.replace(
            vehicles=v.replace(
                target_lane=v.target_lane.at[1].set(1), lane_change_elapsed=v.lane_change_elapsed.at[1].set(0.0)
            )
        )
    return state


@pytest.mark.parametrize("changing", [False, True])
def test_far_lane_watch_waits_for_a_car_two_lanes_over(env, params, decide, changing):
    state = _two_lanes_over(env, params, changing)
    watching = ExpertParams.default(watch_far_lane=True)
    assert int(decide(state, watching)) != actions.LANE_RIGHT
    # The default expert goes unless the car has begun changing into its target lane.
    assert (int(decide(state, ExpertParams.default())) == actions.LANE_RIGHT) == (not changing)
    # The same car far behind and slower blocks nobody.
    v = state.vehicles
    gone = state.replace(vehicles=v.replace(x=v.x.at[1].set(-60.0), speed=v.speed.at[1].set(1.0)))
    assert int(decide(gone, watching)) == actions.LANE_RIGHT


def test_expert_without_intent_sees_a_lane_change_only_once_the_box_moves(env, params, decide):
    state = _two_lanes_over(env, params, changing=True)
    blind = ExpertParams.default(reads_intent=False)
    assert int(decide(state, ExpertParams.default())) != actions.LANE_RIGHT  # reads the reservation
    assert int(decide(state, blind)) == actions.LANE_RIGHT  # the box is still in lane 2
    assert int(decide(state, ExpertParams.default(watch_far_lane=True, reads_intent=False))) != actions.LANE_RIGHT
    v = state.vehicles  # half a lane over: now its box overlaps lane 1
    moved = state.replace(vehicles=v.replace(y=v.y.at[1].add(-1.75)))
    assert int(decide(moved, blind)) != actions.LANE_RIGHT


@EPISODES
def test_far_lane_watch_keeps_the_expert_safe(outcomes, episodes):
    out = outcomes("expert_far_lane", episodes)
    assert out.collision.sum() == 0
    assert out.success.mean() >= 0.93  # 3000-episode figure (benchmarks/policy_baselines.py): 97.0 %


def test_the_speed_plan_cruises_slower_on_short_roads_and_brakes_near_the_deadline(env, params, decide):
    from conftest import clear_traffic, place_vehicle

    _, state = env.reset(jax.random.key(5), params)
    state = clear_traffic(state)
    short = state.replace(scenario=state.scenario.replace(goal_distance=jnp.float32(180.0)))
    # In the shoulder lane at 4.5 m/s: that is 180 m / 40 s, too fast for 180 m / 60 s.
    done = place_vehicle(short, 0, x=0.0, lane=3, speed=4.5)
    assert int(decide(done, ExpertParams.default(cruise_time=40.0))) == actions.MAINTAIN
    assert int(decide(done, ExpertParams.default(cruise_time=60.0))) == actions.BRAKE
    # Three lanes to cross, a slower car just behind in the target lane: it pulls clear,
    # unless the room left, less the deadline margin, no longer covers three changes.
    ego = place_vehicle(short, 0, x=0.0, lane=0, speed=4.5).replace(step=jnp.asarray(1, jnp.int32))
    blocked = place_vehicle(ego, 1, x=-3.0, lane=1, speed=3.5)
    needed = 3 * float(params.ego_lane_change_duration) * 4.5
    at = blocked.replace(scenario=blocked.scenario.replace(goal_distance=jnp.float32(needed + 50.0)))
    assert int(decide(at, ExpertParams.default(deadline_margin=20.0))) == actions.ACCELERATE
    assert int(decide(at, ExpertParams.default(deadline_margin=80.0))) == actions.BRAKE
