"""Shared, compiled-once fixtures. Tests use the default (paper) scenario unless noted."""

import jax
import jax.numpy as jnp
import pytest

from jaxlc import LaneChangeEnv
from jaxlc.sim.state import EGO, EnvState


@pytest.fixture(scope="session")
def env():
    return LaneChangeEnv()


@pytest.fixture(scope="session")
def params(env):
    return env.default_params


@pytest.fixture(scope="session")
def reset(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="session")
def step(env):
    return jax.jit(env.step)


@pytest.fixture(scope="session")
def step_env(env):
    return jax.jit(env.step_env)


def clear_traffic(state: EnvState, behind: float = 1e4) -> EnvState:
    """Move every surrounding vehicle far behind the ego, crawling at 1 m/s: out of its
    way, out of its sight, and never closing in (so TTCs stay infinite)."""
    v = state.vehicles
    traffic = jnp.arange(v.num) != EGO
    crawl = jnp.where(traffic, 1.0, v.speed)
    return state.replace(
        vehicles=v.replace(
            x=jnp.where(traffic, v.x - behind, v.x),
            speed=crawl,
            desired_speed=jnp.where(traffic, 1.0, v.desired_speed),
        )
    )


def place_vehicle(state: EnvState, i: int, x: float, lane: int, speed: float, lane_width: float = 3.5) -> EnvState:
    """Put traffic vehicle i (1-based index into the vehicle arrays) at x in lane, cruising."""
    v = state.vehicles
    return state.replace(
        vehicles=v.replace(
            x=v.x.at[i].set(x),
            y=v.y.at[i].set(lane * lane_width),
            speed=v.speed.at[i].set(speed),
            desired_speed=v.desired_speed.at[i].set(speed),
            lane=v.lane.at[i].set(lane),
            target_lane=v.target_lane.at[i].set(lane),
            lateral_speed=v.lateral_speed.at[i].set(0.0),
        )
    )
