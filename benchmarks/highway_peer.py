"""Decision-step throughput of the peer simulator highway-env (exit-v0).

Self-contained (numpy + highway-env + gymnasium, no jax) so a benchmark can
report jaxlc throughput as a ratio to highway-env measured in the same run.

Setting: ``exit-v0`` with an 80x45 grayscale image observation stacked 4 deep
(observation shape ``(4, 80, 45)``), offscreen rendering (``render_mode=None``),
uniformly random discrete actions.  Episodes that end are reset inside the
timed region, because resets are part of the cost of collecting experience.

Requires ``highway-env==1.12.1`` (pulls gymnasium and pygame-ce).
"""

from __future__ import annotations

import os
import statistics
import time
import warnings

ENV_ID = "exit-v0"
OBS_SHAPE = (4, 80, 45)  # (stack_size, width, height) as highway-env lays it out
WARMUP_STEPS = 5


def _headless() -> None:
    """Select SDL's headless "offscreen" video driver (inherited by workers).

    Not "dummy": highway-env 1.12.1 turns its EnvViewer off when
    SDL_VIDEODRIVER == "dummy", so image observations come back all zeros and
    the rendering cost silently drops out of the measurement.
    """
    if os.environ.get("SDL_VIDEODRIVER", "dummy") == "dummy":
        os.environ["SDL_VIDEODRIVER"] = "offscreen"
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def highway_env_available() -> bool:
    """True if ``import highway_env, gymnasium`` works."""
    _headless()
    try:
        import gymnasium  # noqa: F401
        import highway_env  # noqa: F401
    except Exception:  # noqa: BLE001 - any failure to import the peer means: no peer here
        return False
    return True


def highway_env_config() -> dict:
    """Config override merged into exit-v0's defaults.

    highway-env's ``configure`` does a shallow ``dict.update``, so this
    ``"observation"`` entry replaces exit-v0's default ExitObservation entirely.
    """
    return {
        "observation": {
            "type": "GrayscaleObservation",
            "observation_shape": (80, 45),
            "stack_size": 4,
            "weights": [0.2989, 0.5870, 0.1140],  # RGB -> luma
            "scaling": 1.75,
        }
    }


def _make_env():
    """Build one exit-v0 env with the grayscale config (also runs in workers)."""
    _headless()
    import gymnasium
    import highway_env  # noqa: F401  (registers the envs)

    with warnings.catch_warnings():  # "exit-v0 is out of date": v0 is what we compare against
        warnings.filterwarnings("ignore", message=".*out of date", category=DeprecationWarning)
        return gymnasium.make(ENV_ID, config=highway_env_config(), render_mode=None)


def _check_obs(obs, batch: int | None = None) -> None:
    """Assert the stacked-frame shape and that something was actually rendered."""
    expected = OBS_SHAPE if batch is None else (batch,) + OBS_SHAPE
    assert obs.shape == expected, f"observation shape {obs.shape}, expected {expected}"
    assert obs.any(), "observation is all zeros: highway-env rendering is disabled"


def _time_single(steps: int, repeats: int, seed: int) -> list[float]:
    env = _make_env()
    try:
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        _check_obs(obs)
        for _ in range(WARMUP_STEPS):
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                obs, _ = env.reset()
        _check_obs(obs)

        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(steps):
                _, _, term, trunc, _ = env.step(env.action_space.sample())
                if term or trunc:
                    env.reset()
            rates.append(steps / (time.perf_counter() - t0))
        return rates
    finally:
        env.close()


def _time_vector(steps: int, repeats: int, num_workers: int, seed: int) -> list[float]:
    import gymnasium
    from gymnasium.vector import AutoresetMode

    # SAME_STEP autoreset: every worker step is a real decision step, and a
    # finished episode is reset within that same (timed) step call.
    # "spawn", not fork: the parent may have JAX (multithreaded) loaded, and forking
    # a multithreaded process can deadlock.
    vec = gymnasium.vector.AsyncVectorEnv(
        [_make_env] * num_workers, autoreset_mode=AutoresetMode.SAME_STEP, context="spawn"
    )
    try:
        vec.action_space.seed(seed)
        obs, _ = vec.reset(seed=seed)
        _check_obs(obs, num_workers)
        for _ in range(WARMUP_STEPS):
            obs, *_ = vec.step(vec.action_space.sample())
        _check_obs(obs, num_workers)

        calls = max(1, -(-steps // num_workers))  # ceil: >= `steps` in total
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(calls):
                vec.step(vec.action_space.sample())
            rates.append(calls * num_workers / (time.perf_counter() - t0))
        return rates
    finally:
        vec.close()


def measure_highway_env(steps: int = 200, repeats: int = 3, num_workers: int = 1, seed: int = 0) -> dict:
    """Decision steps/s of highway-env exit-v0 with an 80x45x4 grayscale observation, random actions.

    num_workers == 1: a single gymnasium env; num_workers >= 2:
    gymnasium.vector.AsyncVectorEnv with that many workers (steps counted over
    all workers, rounded up to a multiple of num_workers).  Each repeat times
    ``steps`` decision steps after a warm-up reset + a few steps; episodes that
    end are reset inside the timed region.
    """
    if steps < 1 or repeats < 1 or num_workers < 1:
        raise ValueError("steps, repeats and num_workers must all be >= 1")
    _headless()
    import highway_env

    if num_workers == 1:
        rates = _time_single(steps, repeats, seed)
    else:
        rates = _time_vector(steps, repeats, num_workers, seed)
    return {
        "env": f"highway-env {ENV_ID}",
        "num_workers": num_workers,
        "steps_per_s_median": statistics.median(rates),
        "steps_per_s_min": min(rates),
        "steps_per_s_max": max(rates),
        "repeats": rates,
        "version": highway_env.__version__,
    }


if __name__ == "__main__":
    if not highway_env_available():
        raise SystemExit("highway-env is not installed (pip install highway-env==1.12.1)")
    for workers in (1, 2):
        t0 = time.perf_counter()
        r = measure_highway_env(steps=100, repeats=3, num_workers=workers)
        print(
            f"{r['env']} (v{r['version']}), {workers} worker(s): "
            f"median {r['steps_per_s_median']:.1f} steps/s "
            f"[min {r['steps_per_s_min']:.1f}, max {r['steps_per_s_max']:.1f}] "
            f"({time.perf_counter() - t0:.1f} s incl. setup)"
        )
