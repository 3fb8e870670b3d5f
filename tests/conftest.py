"""Shared, compiled-once fixtures. Tests use the default (paper) scenario unless noted."""

import dataclasses
import gc
import os
import shutil
import tempfile

# One persistent compilation cache for the whole session, this process and every
# subprocess it starts (pytest-xdist's workers, CLI runs, the kill -9 test, notebook
# kernels inherit the environment): a program compiled once is loaded, not compiled again, by the others.
# Set before jax is imported, so that jax reads it; a fresh directory per session.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxlc-tests-jax-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")

import jax
import jax.numpy as jnp
import pytest

from jaxlc import LaneChangeEnv
from jaxlc.sim.state import EGO, EnvState

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"])
)


# LLVM's optimisation off, and XLA:CPU's older elemental emitter instead of its fusion
# emitters (which take about twice as long to generate code for the same program).
TESTS_XLA_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")


def pytest_configure(config):
    """The tests compile with the cheapest code generation: they are bound by compile time,
    not run time, and the programs compute the same results. (tests/test_learning.py trains in
    a subprocess at XLA's defaults, what users run.) Set before the first computation
    initialises the backend; subprocesses inherit it. A flag the caller set is kept."""
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in TESTS_XLA_FLAGS:
        if flag.split("=")[0] not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags


# The few programs a test runs at length (hundreds of episodes, the planner's searches) compile
# at LLVM's first optimisation level instead: longer to compile than at level 0, far faster to
# run. (A jit's compiler_options apply to the programs it inlines.)
LONG_RUNNING = {"xla_backend_optimization_level": 1}


def jit_long_running(fun, **kwargs):
    """``jax.jit`` for a program a test runs at length (``LONG_RUNNING``)."""
    return jax.jit(fun, compiler_options=LONG_RUNNING, **kwargs)


# The longest module (the smoke run and what reads it) runs first: pytest-xdist hands out
# whole files in collection order, and a long file handed out last keeps the run waiting.
LONGEST_FIRST = ("test_train.py",)


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.path.name not in LONGEST_FIRST)  # stable: order kept otherwise


def pytest_sessionfinish(session, exitstatus):
    if _OWN_CACHE:
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


def pytest_unconfigure(config):
    """The process ends next. pytest's cleanup then runs five full garbage collections, each
    walking a heap of thousands of traced and compiled programs; a worker that takes over 5 s to
    end is sent a SIGINT by pytest-xdist's execnet, which lands in a gc callback as a
    KeyboardInterrupt warning. One collection, then the survivors frozen out of the rest."""
    gc.collect()
    gc.freeze()


def _jitted(method):
    compiled = jax.jit(method, static_argnums=0)
    return lambda self, *args: compiled(self, *args)


@dataclasses.dataclass(frozen=True)
class JittedEnv(LaneChangeEnv):
    """LaneChangeEnv with its entry points jitted. A test that calls them outside jit then
    runs one compiled program instead of dispatching op by op (which compiles hundreds of
    one-op programs, seconds per call signature); inside jit or vmap they simply nest."""

    reset = _jitted(LaneChangeEnv.reset)
    step = _jitted(LaneChangeEnv.step)
    reset_env = _jitted(LaneChangeEnv.reset_env)
    step_env = _jitted(LaneChangeEnv.step_env)


@pytest.fixture(scope="session")
def env():
    return JittedEnv()


@pytest.fixture(scope="session")
def params(env):
    return env.default_params


@pytest.fixture(scope="session")
def rule_params(env):
    """The wider task the scripted rule is built for: the ego's target speed in 0-60 km/h
    (docs/configs/default_0_60.toml); it waits for gaps by slowing below the traffic."""
    return env.default_params.replace(ego_speed_min=jnp.float32(0.0), ego_speed_max=jnp.float32(60.0 / 3.6))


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


def ego_start_lateral(run_dir: str) -> float:
    """The ego's lateral position at reset in a run's scenario: the centre of lane 0,
    where it stays unless it changes lane."""
    from jaxlc.config import load_config

    cfg = load_config(os.path.join(run_dir, "config.toml"))
    _, state = cfg.make_env().reset_env(jax.random.PRNGKey(0), cfg.env_params())
    return float(state.vehicles.y[EGO])


def prefer_lane_right(net_params, by: float):
    """The same networks with every advantage (or Q) head's lane-right bias raised by ``by``:
    their argmax is then a right change everywhere, leading the best decision in lane by ``by``."""
    from jaxlc import actions

    def shift(path, leaf):
        keys = [getattr(k, "key", None) for k in path]
        if keys[-2:] in (["advantage", "bias"], ["q", "bias"]):
            return jnp.asarray(leaf).at[..., actions.LANE_RIGHT].add(by)
        return leaf

    return jax.tree_util.tree_map_with_path(shift, net_params)


def messages(stderr: str) -> list[str]:
    """stderr's lines without the progress bars' (tqdm redraws a bar's line after a carriage
    return): what a command said, e.g. its one-line error."""
    return [line for line in stderr.split("\n") if "\r" not in line and line.strip()]
