"""Exported policies: one trained network per file, playable without the run's checkpoints.

    policy = jaxlc.load_policy("runs/default/policies/d3qn_demo_seed0.msgpack")  # jaxlc.harness.policy_file
    frames = jaxlc.viz.run_episode(policy.env, policy.policy, 0, policy.env_params)

``jaxlc train`` writes ``<run>/policies/<method>_seed<seed>.msgpack`` for every D3QN member
and BC seed: a flax msgpack of the network's parameters, the network config
(``D3QNConfig`` fields), the method and seed, the run's config (``to_dict``: what
``Config.make_env()`` needs to build the observations the network reads, and the run's
``eval.change_margin``), the jaxlc version and ``format_version``: a file of another format is
refused in one line. A checkpoint holds replay buffers and optimiser state too; a policy file
holds only the network.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxlc import __version__
from jaxlc.agent import d3qn
from jaxlc.config import ConfigError, from_dict, to_dict
from jaxlc.errors import other_format
from jaxlc.evaluation import heldout as ev
from jaxlc.evaluation.decisions import cautious_argmax
from jaxlc.files import atomic_write

FORMAT = "jaxlc-policy"
# The layout of a policy file: its keys, the network's parameters and the config it holds
# (``to_dict``: a new jaxlc.config.FORMAT_VERSION is a new version here too).
FORMAT_VERSION = 2
POLICY_DIR = "policies"


class PolicyFileError(ValueError):
    """A file that is not a readable jaxlc policy; the message names it."""


def policy_path(run_dir: str, method: str, seed: int) -> str:
    return os.path.join(run_dir, POLICY_DIR, f"{method}_seed{seed}.msgpack")


def _agent_dict(agent: d3qn.D3QNConfig) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(agent).items()}


def save_policy(path: str, params, agent: d3qn.D3QNConfig, method: str, seed: int, cfg) -> None:
    """Write one network (unstacked ``params``) and what is needed to play it, atomically."""
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "jaxlc_version": __version__,
        "method": method,
        "seed": int(seed),
        "agent": _agent_dict(agent),
        "config": to_dict(cfg),
        "params": serialization.to_state_dict(jax.tree.map(np.asarray, params)),
    }
    data = serialization.msgpack_serialize(payload)
    atomic_write(path, lambda f: f.write(data), binary=True)


def export_policies(run_dir: str, cfg, members, rl_params, bc_params, bc_agent: d3qn.D3QNConfig) -> list[str]:
    """Every trained network of a run: the D3QN members (``rl_params`` stacked over
    ``members``) and the BC seeds (``bc_params`` stacked over ``cfg.seeds``); the paths."""
    paths = []
    jobs = (
        [(m, s, rl_params, i, cfg.agent_config()) for i, (m, s) in enumerate(members)] if rl_params is not None else []
    )
    if bc_params is not None:
        jobs += [("bc", s, bc_params, i, bc_agent) for i, s in enumerate(cfg.seeds)]
    for method, seed, stacked, i, agent in jobs:
        path = policy_path(run_dir, method, seed)
        save_policy(path, jax.tree.map(lambda x, i=i: np.asarray(x[i]), stacked), agent, method, seed, cfg)
        paths.append(path)
    return paths


@dataclasses.dataclass(frozen=True)
class LoadedPolicy:
    """One exported network and the environment it was trained in."""

    path: str
    method: str  # "d3qn_demo", "d3qn", "bc", ... (or an ablation arm)
    seed: int
    params: Any  # the network's parameters (with twin networks, a pair)
    agent: d3qn.D3QNConfig
    cfg: Any  # the run's Config
    jaxlc_version: str

    @property
    def env(self):
        return self.cfg.make_env()

    @property
    def env_params(self):
        return self.cfg.env_params()

    @property
    def change_margin(self) -> float:
        """The run's decision-time caution of its Q-networks (BC keeps its argmax)."""
        return 0.0 if self.method == "bc" else float(self.cfg.eval.change_margin)

    def make_policy(self, change_margin: float | None = None):
        """``policy(key, obs, state, params)`` for the rollout code; the run's margin by default."""
        return ev.greedy_policy(self.params, self.agent, self.change_margin if change_margin is None else change_margin)

    @property
    def policy(self):
        return self.make_policy()

    def actions(self, obs: jax.Array) -> jax.Array:
        """(B, H, W, K) uint8 observations -> (B,) int32 decisions (with the run's margin)."""
        return cautious_argmax(d3qn.q_values(self.params, obs, self.agent), self.change_margin)


def _fail(path: str, what: str) -> PolicyFileError:
    return PolicyFileError(f"policy file {path}: {what}")


def load_policy(path: str | os.PathLike) -> LoadedPolicy:
    """Read a policy file written by ``jaxlc train``; a bad file is a one-line
    PolicyFileError naming it."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise _fail(path, "does not exist") from None
    except OSError as err:
        raise _fail(path, f"cannot be read ({err.strerror})") from None
    try:
        payload = serialization.msgpack_restore(raw)
    except Exception:  # noqa: BLE001 - msgpack raises many kinds for damaged data
        payload = None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise _fail(path, "not a jaxlc policy (expected a <run>/policies/*.msgpack file that jaxlc train writes)")
    version = payload.get("jaxlc_version", "?")
    if payload.get("format_version") != FORMAT_VERSION:
        fix = "train its run again, or use the jaxlc that wrote it"
        found, writer = payload.get("format_version"), payload.get("jaxlc_version")
        raise PolicyFileError(other_format(path, "policy file", found, FORMAT_VERSION, __version__, fix, writer))
    try:
        agent_fields = {k: tuple(v) if isinstance(v, list) else v for k, v in payload["agent"].items()}
        agent = d3qn.D3QNConfig(**agent_fields).validate()
        cfg = from_dict(payload["config"])
        obs_shape = cfg.make_env().observation_shape
        like = jax.eval_shape(lambda: d3qn.init(jax.random.PRNGKey(0), agent, obs_shape).params)
        params = serialization.from_state_dict(like, payload["params"])
        for want, got in zip(jax.tree.leaves(like), jax.tree.leaves(params)):
            if np.shape(got) != want.shape:
                raise ValueError(f"a parameter of shape {np.shape(got)} where the network has {want.shape}")
        method, seed = str(payload["method"]), int(payload["seed"])
    except (KeyError, TypeError, ValueError, ConfigError) as err:
        detail = f"missing {err}" if isinstance(err, KeyError) else str(err).splitlines()[0][:200]
        raise _fail(path, f"damaged or from an incompatible jaxlc ({version}): {detail}") from None
    return LoadedPolicy(path, method, seed, params, agent, cfg, str(version))


def evaluate_policy(loaded: LoadedPolicy, episodes: int, eval_seed: int, change_margin: float | None = None) -> dict:
    """Greedy outcomes of one policy on ``episodes`` held-out scenarios of its seed (the
    scenarios the run's evaluation gave that seed): ``summarize``'s dict."""
    margin = loaded.change_margin if change_margin is None else change_margin
    stacked = jax.tree.map(lambda x: jnp.asarray(x)[None], loaded.params)
    keys = ev.eval_key(eval_seed, loaded.seed)[None]
    outcomes = ev.evaluate_networks(loaded.env, loaded.env_params, loaded.agent, stacked, keys, episodes, margin)
    return ev.summarize(outcomes, [loaded.seed])
