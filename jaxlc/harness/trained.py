"""A trained run read back: its config, demos, the newest checkpoint's networks and BC's.

    run = load_trained("runs/default")         # run.rl_params stacked over run.members

What evaluations and analyses of a saved run need, without the training loop: the
members' names (``arms``), BC's network (``bc_agent``) and the restoring of both kinds of
networks. A study's directory (``study.json``) lists its ablation arms (``saved_variants``).
"""

from __future__ import annotations

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc import __version__
from jaxlc.config import Config, load_config
from jaxlc.demos import format as demo_format
from jaxlc.errors import RunError, other_format
from jaxlc.harness.checkpoint import CheckpointError, Checkpoints, load_params
from jaxlc.harness.metrics import read_csv
from jaxlc.harness.rundir import CONFIG_FILE
from jaxlc.harness.sweep import Variant, build_sweep

STUDY_FILE = "study.json"
STUDY_FORMAT = 1  # study.json's layout: {"format", "study", "values", "arms": [Variant fields]}


def read_study(run_dir: str) -> dict | None:
    """A study directory's study.json (None for a training run); another format is refused."""
    path = os.path.join(run_dir, STUDY_FILE)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        study = json.load(f)
    if study.get("format") != STUDY_FORMAT:
        fix = "rerun the study with this jaxlc"
        raise RunError(other_format(path, "study file", study.get("format"), STUDY_FORMAT, __version__, fix))
    return study


def study_record(study: str, values, variants: list[Variant]) -> dict:
    """study.json's contents for these arms (what ``saved_variants`` reads back)."""
    arms = [dataclasses.asdict(v) for v in variants]
    return {"format": STUDY_FORMAT, "study": study, "values": list(values), "arms": arms}


def saved_variants(run_dir: str) -> list[Variant] | None:
    """The ablation arms of a study's directory (None for a training run)."""
    study = read_study(run_dir)
    if study is None:
        return None
    return [Variant(**{**arm, "overrides": tuple(arm["overrides"])}) for arm in study["arms"]]


def arms(members) -> list[str]:
    """The methods (or ablation arms) of a sweep's members, in order."""
    return list(dict.fromkeys(m for m, _ in members))


def bc_agent(cfg: Config):
    """BC trains one network of the D3QN architecture (never a twin pair)."""
    return dataclasses.replace(cfg.agent_config(), twin=False)


def load_bc(bc_dir: str, cfg: Config, demos):
    """The saved BC networks; a RunError when they do not fit this config's network."""
    try:
        return load_params(bc_dir, _bc_like(cfg, demos))
    except Exception as err:  # noqa: BLE001 - orbax raises many kinds for a mismatch or damage
        raise RunError(
            f"{bc_dir} does not read back into this config's BC networks ({type(err).__name__}: "
            f"{str(err)[:160]}); was the run's {CONFIG_FILE} edited?"
        ) from None


def _bc_like(cfg: Config, demos):
    """Host (numpy) zeros shaped like the stacked BC networks: BC parameters are saved and
    restored as host arrays (every process of a multi-process run holds them whole)."""
    agent = bc_agent(cfg)
    obs = jnp.zeros((1,) + cfg.make_env().observation_shape, jnp.uint8)
    one = jax.eval_shape(lambda k: agent.network().init(k, obs), jax.random.PRNGKey(0))
    return jax.tree.map(lambda x: np.zeros((len(cfg.seeds),) + x.shape, x.dtype), one)


@dataclasses.dataclass
class TrainedRun:
    """A saved run's config and its trained networks (newest checkpoint)."""

    cfg: Config
    env: object  # the LaneChangeEnv of cfg
    env_params: object  # its EnvParams
    demos: object  # DemoSet or None
    rl_params: object  # stacked over members, or None
    members: list
    rows: list[dict]
    bc_params: object  # stacked over seeds, or None


def load_trained(run_dir: str) -> TrainedRun:
    """Read a run directory: config, demos, the newest readable checkpoint, BC networks."""
    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.exists(path):
        raise RunError(f"{run_dir}: no {CONFIG_FILE} there, so it is not a jaxlc run directory")
    cfg = load_config(path, saved=True)
    env, env_params = cfg.make_env(), cfg.env_params()
    demos_path = os.path.join(run_dir, "demos.npz")
    demos = demo_format.load(demos_path, env.config, env_params) if os.path.exists(demos_path) else None
    rl_params, members, rows = None, [], []
    if cfg.rl_methods:
        sweep = build_sweep(cfg, demos, saved_variants(run_dir))
        ckpts = Checkpoints(os.path.join(run_dir, "checkpoints"), keep=cfg.train.keep_checkpoints)
        try:
            restored = ckpts.restore_latest(sweep.init())
        except CheckpointError as err:
            raise RunError(f"{run_dir}: {err}") from None
        finally:
            ckpts.close()
        if restored is None:
            raise RunError(f"{run_dir}: no readable checkpoint in {ckpts.directory}")
        step, state, _ = restored
        if step < cfg.num_chunks:
            print(
                f"warning: the newest checkpoint is chunk {step} of {cfg.num_chunks}: the run did not finish; "
                f"evaluating it as it stands (resume it with jaxlc train --resume {run_dir})"
            )
        rl_params, members = state.agent.params, sweep.members
        csv_path = os.path.join(run_dir, "train_metrics.csv")
        rows = read_csv(csv_path) if os.path.exists(csv_path) else []
    bc_params = None
    if "bc" in cfg.run.methods:
        bc_dir = os.path.join(run_dir, "checkpoints", "bc")
        if not os.path.exists(bc_dir):
            raise RunError(f"{run_dir}: the run lists bc but {bc_dir} is missing")
        bc_params = load_bc(bc_dir, cfg, demos)
    return TrainedRun(cfg, env, env_params, demos, rl_params, members, rows, bc_params)
