"""Experiment configs: frozen, validated dataclasses, read from TOML files.

    cfg = load_config("quick", overrides=["train.env_steps=2000"])  # a built-in name or a path
    cfg.train.batch_size, cfg.agent_config(), cfg.hyper_params(), cfg.make_env(), cfg.env_params()

The sections' dataclasses are the default run, the one source of every default: those below,
and the parts' own where a section is one ([env] ``EnvConfig``, [agent] ``D3QNConfig``, [bc]
``BCHyper``; their fields marked ``config: False`` are derived, not read). ``configs/default.toml`` is generated from them (``jaxlc config > jaxlc/configs/default.toml``;
a test keeps the two equal) and the other configs only say how they differ. Every section of
a file is one dataclass; a key that is not a field, a value of the wrong type, or a value out
of range is a ``ConfigError`` that names ``section.key`` and says what is allowed. A
top-level ``base = "other.toml"`` starts from another file instead of the defaults.
Schedules are fractions of the run, so ``train.env_steps=N`` keeps them consistent; the
agent takes counts (absolute) and traced arrays: [hyper] is ``D3QNHyper`` field for field but
the schedules, and ``Config.hyper_params()`` converts (``bc_hyper()`` casts BC's step size).
[teacher]'s defaults are the scripted expert's ``DEFAULTS``; tests/test_config.py checks all of it.
``dumps_toml`` writes the resolved config (every field, with its comment) so a run directory
records exactly what ran; it loads back to the same config. What it writes carries
``format_version = FORMAT_VERSION``: a file that names another version is refused in one line,
and a run's config.toml must name it (``load_config(..., saved=True)``); a hand-written
config may leave it out.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import io
import math
import os
import sys
import tokenize
from typing import Any

import jax.numpy as jnp

from jaxlc import __version__
from jaxlc.agent.bc import BCHyper
from jaxlc.agent.d3qn import LOSSES, TARGET_UPDATES, D3QNConfig, D3QNHyper
from jaxlc.agent.networks import CONV_IMPLS
from jaxlc.demos.expert import DEFAULTS as EXPERT
from jaxlc.demos.expert import HUMAN_LIKE, ExpertParams
from jaxlc.demos.planner import PlannerConfig
from jaxlc.env import LaneChangeEnv
from jaxlc.errors import other_format
from jaxlc.evaluation.decisions import ENSEMBLE_RULES
from jaxlc.evaluation.heldout import SPLITS
from jaxlc.evaluation.policies import POLICIES, TEACHER
from jaxlc.files import write_text
from jaxlc.replay import MODES
from jaxlc.sim.params import RANDOMIZABLE, EnvConfig, EnvParams, ScenarioRanges

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PAPER_METHODS = ("d3qn_demo", "d3qn", "bc")  # the paper's Table 3
METHODS = PAPER_METHODS + ("d3qn_dagger",)  # and d3qn_demo with the expert labelling its own states
RL_METHODS = ("d3qn_demo", "d3qn", "d3qn_dagger")
DEMO_METHODS = ("d3qn_demo", "bc", "d3qn_dagger")  # methods that learn from the demonstrations
DEMO_SOURCES = ("expert", "human_like")
# The layout of the TOML that ``dumps_toml`` writes (and of the ``to_dict`` that checkpoints
# and policy files hold): a key renamed, removed or meaning something else is a new version.
FORMAT_VERSION = 1


class ConfigError(ValueError):
    """A config file or override that cannot be used; the message names the key."""


@dataclasses.dataclass(frozen=True)
class RunSection:
    """Which methods train, and on how many seeds."""

    name: str = "default"  # the run directory is runs/<name> unless --out names one
    seeds: int = 3  # training seeds per method
    first_seed: int = 0  # seeds are first_seed .. first_seed + seeds - 1
    # From d3qn_demo, d3qn, bc (the paper's Table 3, the default) and d3qn_dagger: d3qn_demo
    # whose own transitions the scripted expert labels as they are collected (see [teacher]).
    methods: tuple[str, ...] = PAPER_METHODS


@dataclasses.dataclass(frozen=True)
class DemoSection:
    """The demonstrations: files, or scripted expert episodes generated for the run."""

    episodes: int = 500  # scripted expert episodes generated when no files are given
    source: str = "expert"  # "expert" or "human_like" (the scripted demonstrators)
    seed: int = 7_000_000  # scenario seed of the generated demonstrations
    files: tuple[str, ...] = ()  # demo files (human or expert); replace the generated ones
    drop_collisions: bool = True  # keep safe demonstrations only, as the paper does
    # Decisions the demonstrator watches before its first lane change: the learner's first
    # observation is one frame repeated and shows no speeds.
    observe_steps: int = 1
    # The demonstrator (and d3qn_dagger's teacher) also leaves a gap to the vehicles of the
    # lane beyond its target lane, which may begin changing into the same gap.
    watch_far_lane: bool = True
    # The demonstrator plans with the simulator (jaxlc.demos.planner): every decision it
    # rolls the road forward under speed and lane-change plans and takes the first command
    # of the best safe one ([planner] is its search). false: the scripted one-decision rule
    # (jaxlc.demos.expert), which d3qn_dagger's teacher always drives.
    plan: bool = True
    # The rule's speed plan (d3qn_dagger's teacher drives the same): it cruises at most at
    # goal_distance / cruise_time (slower on shorter roads), and brakes to buy time once the
    # room left for the lanes still to cross, less deadline_margin, runs short.
    cruise_time: float = EXPERT["cruise_time"]  # s
    deadline_margin: float = EXPERT["deadline_margin"]  # m kept in hand before the goal
    # Noise of the "expert" source (the "human_like" source fixes its own: 0.5 and 0.1).
    hesitation: float = 0.0  # probability of postponing an acceptable lane change, per decision
    # Probability of a random speed command in place of "maintain": more positions relative
    # to the gaps, every lane-change label still the expert's (the teacher stays noiseless).
    speed_noise: float = 0.5


@dataclasses.dataclass(frozen=True)
class TrainSection:
    """Sizes of the training loop, per sweep member (static: a change recompiles)."""

    num_envs: int = 8  # environments per sweep member
    env_steps: int = 120_000  # transitions collected per member (all its environments together)
    learning_starts: int = 512  # transitions collected (epsilon-greedy) before the first update
    # DQfD's pre-training: gradient updates on the demonstrations alone before the first env
    # step, for every member that samples demos (d3qn_demo, d3qn_dagger); 0: none.
    pretrain_updates: int = 0
    batch_size: int = 32  # transitions per gradient update
    updates_per_step: int = 1  # gradient updates per vector step (num_envs transitions)
    chunk_steps: int = 50  # vector steps per compiled chunk (one progress / log point)
    # Chunks between checkpoints (and always at the end). Each one compresses the whole sweep
    # state, replay buffers included, so frequent ones slow a CPU run.
    checkpoint_every: int = 50
    keep_checkpoints: int = 2  # the newest checkpoints kept on disk
    shard_members: bool = True  # spread the members over all local devices (when they divide evenly)


@dataclasses.dataclass(frozen=True)
class HyperSection:
    """Traced D3QN hyperparameters: one value per sweep member, so an ablation can vary them."""

    gamma: float = 0.95  # discount
    learning_rate: float = 5e-4  # initial Adam step size
    # The step size decays linearly over this fraction of the run's gradient updates ...
    lr_decay_fraction: float = 1.0
    lr_final_fraction: float = 0.05  # ... to this fraction of itself (1: constant)
    epsilon_start: float = 1.0  # exploration: the probability of a random action, at first ...
    epsilon_end: float = 0.1  # ... and after the decay
    # Epsilon goes linearly from epsilon_start to epsilon_end over this fraction of
    # train.env_steps (1/12: the first 10,000 of the default's 120,000), then stays.
    epsilon_decay_fraction: float = 1 / 12
    huber_delta: float = 1.0  # for agent.loss = "huber"
    polyak_tau: float = 0.005  # for agent.target_update = "polyak"
    margin: float = 0.8  # DQfD's large margin (Q-value units)
    # DQfD's large-margin loss on demonstration samples: the demonstrated action's Q above
    # every other by the margin. Vanilla d3qn samples no demos, so it is unaffected.
    margin_weight: float = 3.0
    l2_weight: float = 0.0  # L2 regularisation of the network (DQfD: 1e-5)
    # d3qn_dagger only: the margin loss on its own transitions, toward the expert's label.
    teacher_margin_weight: float = 3.0


@dataclasses.dataclass(frozen=True)
class ReplaySection:
    """Every D3QN member's replay buffer (the demonstrations are kept in a store of their own)."""

    capacity: int = 40_000  # agent transitions per member (the demonstrations are kept apart)
    mode: str = "ratio"  # "uniform" (over demos + agent data) | "ratio" | "prioritized"
    demo_share: float = 0.25  # d3qn_demo's demo fraction of a batch ("ratio", "prioritized")
    n_step: int = 3  # n-step returns
    alpha: float = 0.6  # prioritized only: priority exponent ...
    beta: float = 0.4  # ... and importance-weight exponent
    eps_agent: float = 1e-3  # prioritized only: priority bonus of agent transitions ...
    eps_demo: float = 1.0  # ... and of demonstrations


@dataclasses.dataclass(frozen=True)
class TeacherSection:
    """The gap acceptance of the expert that labels d3qn_dagger's own transitions (the
    demonstrator's rule, jaxlc.demos.expert; these defaults are the demonstrator's own)."""

    front_margin: float = EXPERT["front_margin"]  # m of bumper gap to the target lane's front vehicle
    rear_margin: float = EXPERT["rear_margin"]  # m to its rear vehicle
    headway: float = EXPERT["headway"]  # s, the gaps grow with speed by this much
    min_ttc: float = EXPERT["min_ttc"]  # s, both TTCs in the target lane must stay above it


@dataclasses.dataclass(frozen=True)
class EvalSection:
    """The held-out evaluation after training."""

    episodes: int = 1000  # held-out episodes per method, split evenly over its seeds (rounded up)
    seed: int = 9_000_000  # scenario seed of the held-out episodes with split = "custom" (the same for every method)
    # Reference policies on the same scenarios: jaxlc.evaluation.policies' names, or "teacher",
    # the run's own labelling expert (the noiseless demonstrator with [teacher]'s gaps).
    baselines: tuple[str, ...] = ("maintain", "random", "expert", "planner")
    # Decision-time caution for the Q-network methods (not BC): the greedy policy takes a
    # lane-change action only where its Q-value beats the best decision in lane by this
    # much, and that decision otherwise; 0 is the paper's argmax (jaxlc analyse caution sweeps it).
    change_margin: float = 0.0
    # Each Q-network method's seed networks also play as one policy (methods with >= 2 seeds;
    # [] skips): "mean" takes the argmax of their mean Q-values, "unanimous" lets any network
    # veto a lane change it would not make (jaxlc.evaluation.decisions.ensemble_argmax). Each
    # rule plays every episode with all the seeds' networks.
    ensembles: tuple[str, ...] = ("mean",)
    # Scenario stream of the held-out episodes, each a fixed seed with one role: "tuning" (9000000,
    # where settings are chosen; the analyses' default), "validation" (8000000), "test" (10000000,
    # reported, never used to choose), or "custom": eval.seed.
    split: str = "test"

    @property
    def scenario_seed(self) -> int:
        """The held-out episodes' scenario seed: the split's, or eval.seed for "custom"."""
        return self.seed if self.split == "custom" else SPLITS[self.split]


# The [demos] fields that are the demonstrator's ExpertParams of the same name: how it drives
# (every source, and d3qn_dagger's teacher too), then the "expert" source's noise.
DRIVING_FIELDS = ("observe_steps", "watch_far_lane", "cruise_time", "deadline_margin")
DEMONSTRATOR_FIELDS = (*DRIVING_FIELDS, "hesitation", "speed_noise")

_SCENARIO_FIELDS = tuple(
    f.name for f in dataclasses.fields(EnvParams) if f.name not in ("traffic_idm", "ego_idm", "randomize")
)
_INTEGER_SCENARIO_FIELDS = ("num_vehicles", "max_steps")

SECTIONS = {
    "run": RunSection,
    "env": EnvConfig,
    "demos": DemoSection,
    "train": TrainSection,
    "agent": D3QNConfig,
    "hyper": HyperSection,
    "replay": ReplaySection,
    "bc": BCHyper,
    "planner": PlannerConfig,
    "teacher": TeacherSection,
    "eval": EvalSection,
}


@dataclasses.dataclass(frozen=True)
class Config:
    run: RunSection = RunSection()
    env: EnvConfig = EnvConfig()
    scenario: tuple[tuple[str, float], ...] = ()  # EnvParams overrides, SI units (m, s, m/s)
    randomize: tuple[tuple[str, tuple[float, float]], ...] = ()  # [scenario.randomize]: ScenarioRanges (low, high)
    demos: DemoSection = DemoSection()
    train: TrainSection = TrainSection()
    agent: D3QNConfig = D3QNConfig()
    hyper: HyperSection = HyperSection()
    replay: ReplaySection = ReplaySection()
    bc: BCHyper = BCHyper()
    planner: PlannerConfig = PlannerConfig()
    teacher: TeacherSection = TeacherSection()
    eval: EvalSection = EvalSection()

    # --- what the rest of the code consumes --------------------------------------------
    def make_env(self) -> LaneChangeEnv:
        return LaneChangeEnv(self.env)

    def env_params(self) -> EnvParams:
        return EnvParams.default(**dict(self.scenario), randomize=ScenarioRanges.none(**dict(self.randomize)))

    def agent_config(self, **overrides) -> D3QNConfig:
        """[agent] for the env's actions; ``overrides`` replace fields (a test's tiny network)."""
        return dataclasses.replace(self.agent, **{"num_actions": self.make_env().num_actions} | overrides).validate()

    def hyper_params(self, pretrained: bool = False, **overrides: float) -> D3QNHyper:
        """[hyper] with its schedules as counts: lr decay over updates (a ``pretrained``
        member's include train.pretrain_updates), epsilon over transitions; ``overrides``
        (numbers) replace D3QNHyper fields."""
        values = dataclasses.asdict(self.hyper)
        updates = self.num_updates + (self.train.pretrain_updates if pretrained else 0)
        values["lr_decay_steps"] = values.pop("lr_decay_fraction") * updates
        values["epsilon_decay_steps"] = values.pop("epsilon_decay_fraction") * self.train.env_steps
        return D3QNHyper(**{k: jnp.asarray(v, jnp.float32) for k, v in (values | overrides).items()})

    def bc_hyper(self, **overrides) -> BCHyper:
        """[bc], its step size a float32 array (traced); ``overrides`` replace fields."""
        hyper = self.bc.replace(**overrides)
        return hyper.replace(learning_rate=jnp.asarray(hyper.learning_rate, jnp.float32))

    def demonstrator_params(self) -> ExpertParams:
        """The scripted demonstrator of [demos]: its source, ``DEMONSTRATOR_FIELDS`` (for the
        "human_like" source only ``DRIVING_FIELDS``: it fixes its own noise)."""
        d = self.demos
        if d.source == "human_like":
            return ExpertParams.human_like(**{k: getattr(d, k) for k in DRIVING_FIELDS})
        return ExpertParams.default(**{k: getattr(d, k) for k in DEMONSTRATOR_FIELDS})

    def demonstrator_planner(self) -> PlannerConfig | None:
        """The demonstrator's search (``demos.plan``), or None for the scripted rule."""
        return self.planner if self.demos.plan else None

    def teacher_params(self) -> ExpertParams:
        """The labelling expert: the noiseless demonstrator (driving as ``DRIVING_FIELDS``
        say) with [teacher]'s gaps."""
        d = self.demos
        return ExpertParams.default(**{k: getattr(d, k) for k in DRIVING_FIELDS}, **dataclasses.asdict(self.teacher))

    @property
    def rl_methods(self) -> tuple[str, ...]:
        return tuple(m for m in self.run.methods if m in RL_METHODS)

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(range(self.run.first_seed, self.run.first_seed + self.run.seeds))

    @property
    def vector_steps(self) -> int:
        """Vector steps of training (after the learning_starts warm-up)."""
        return self.num_chunks * self.train.chunk_steps

    @property
    def warmup_steps(self) -> int:
        return -(-self.train.learning_starts // self.train.num_envs)

    @property
    def num_updates(self) -> int:
        """Gradient updates per D3QN member while it collects data (pre-training not counted)."""
        return self.vector_steps * self.train.updates_per_step

    @property
    def eval_episodes_per_seed(self) -> int:
        return -(-self.eval.episodes // self.run.seeds)

    @property
    def num_chunks(self) -> int:
        t = self.train
        return max(1, -(-(t.env_steps - self.warmup_steps * t.num_envs) // (t.num_envs * t.chunk_steps)))

    def validate(self) -> Config:
        _validate(self)
        return self


# --- validation ---------------------------------------------------------------------------
def is_change_margin(value: float) -> bool:
    """eval.change_margin, --change-margin and caution's --margins: finite and >= 0."""
    return 0 <= value < float("inf")  # False for NaN too


def _need(ok: bool, key: str, expected: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{key} = {value!r} is not allowed: expected {expected}")


def _validate(cfg: Config) -> None:
    r, d, t, a, h, rp, b, e = cfg.run, cfg.demos, cfg.train, cfg.agent, cfg.hyper, cfg.replay, cfg.bc, cfg.eval
    _need(r.seeds >= 1, "run.seeds", "an integer >= 1", r.seeds)
    _need(r.first_seed >= 0, "run.first_seed", "an integer >= 0", r.first_seed)
    _need(len(r.methods) >= 1, "run.methods", f"a non-empty list of {METHODS}", list(r.methods))
    for m in r.methods:
        _need(m in METHODS, "run.methods", f"names from {METHODS}", m)
    _need(len(set(r.methods)) == len(r.methods), "run.methods", "no repeated names", list(r.methods))
    _need(d.episodes >= 1, "demos.episodes", "an integer >= 1", d.episodes)
    _need(d.source in DEMO_SOURCES, "demos.source", f"one of {DEMO_SOURCES}", d.source)
    _need(d.observe_steps >= 0, "demos.observe_steps", "an integer >= 0", d.observe_steps)
    _need(
        math.isfinite(d.cruise_time) and d.cruise_time > 0,
        "demos.cruise_time",
        "a number of seconds > 0",
        d.cruise_time,
    )
    _need(
        math.isfinite(d.deadline_margin) and d.deadline_margin >= 0,
        "demos.deadline_margin",
        "a number of metres >= 0",
        d.deadline_margin,
    )
    for name in ("hesitation", "speed_noise"):
        p = getattr(d, name)
        _need(0.0 <= p <= 1.0, f"demos.{name}", "a probability in [0, 1]", p)
        _need(
            p == 0.0 or d.source == "expert",
            f"demos.{name}",
            f'0 with demos.source = "human_like" (which fixes hesitation {HUMAN_LIKE["hesitation"]} and '
            f"speed noise {HUMAN_LIKE['speed_noise']}); "
            'set it with demos.source = "expert"',
            p,
        )
    for name in (
        "num_envs",
        "env_steps",
        "batch_size",
        "updates_per_step",
        "chunk_steps",
        "checkpoint_every",
        "keep_checkpoints",
    ):
        _need(getattr(t, name) >= 1, f"train.{name}", "an integer >= 1", getattr(t, name))
    _need(t.learning_starts >= 0, "train.learning_starts", "an integer >= 0", t.learning_starts)
    _need(t.pretrain_updates >= 0, "train.pretrain_updates", "an integer >= 0", t.pretrain_updates)
    _need(
        t.learning_starts < t.env_steps,
        "train.learning_starts",
        f"fewer than train.env_steps = {t.env_steps}",
        t.learning_starts,
    )
    _need(all(f >= 1 for f in a.conv_features), "agent.conv_features", "positive integers", list(a.conv_features))
    _need(all(f >= 1 for f in a.hidden), "agent.hidden", "positive integers", list(a.hidden))
    _need(a.conv_impl in CONV_IMPLS, "agent.conv_impl", f"one of {CONV_IMPLS}", a.conv_impl)
    _need(a.loss in LOSSES, "agent.loss", f"one of {LOSSES}", a.loss)
    _need(a.target_update in TARGET_UPDATES, "agent.target_update", f"one of {TARGET_UPDATES}", a.target_update)
    _need(a.target_period >= 1, "agent.target_period", "an integer >= 1", a.target_period)
    _need(a.max_grad_norm > 0, "agent.max_grad_norm", "> 0", a.max_grad_norm)
    try:
        cfg.planner.validate()
    except ValueError as err:
        raise ConfigError(str(err).replace("PlannerConfig.", "planner.")) from None
    _need(0 < h.gamma < 1, "hyper.gamma", "in (0, 1)", h.gamma)
    _need(h.learning_rate > 0, "hyper.learning_rate", "> 0", h.learning_rate)
    _need(
        h.lr_decay_fraction > 0, "hyper.lr_decay_fraction", "> 0 (a fraction of the run's updates)", h.lr_decay_fraction
    )
    _need(0 <= h.lr_final_fraction <= 1, "hyper.lr_final_fraction", "in [0, 1]", h.lr_final_fraction)
    for name in ("epsilon_start", "epsilon_end"):
        _need(0 <= getattr(h, name) <= 1, f"hyper.{name}", "in [0, 1]", getattr(h, name))
    _need(
        h.epsilon_decay_fraction > 0,
        "hyper.epsilon_decay_fraction",
        "> 0 (a fraction of train.env_steps)",
        h.epsilon_decay_fraction,
    )
    _need(h.huber_delta > 0, "hyper.huber_delta", "> 0", h.huber_delta)
    _need(0 < h.polyak_tau <= 1, "hyper.polyak_tau", "in (0, 1]", h.polyak_tau)
    for name in ("margin", "margin_weight", "l2_weight", "teacher_margin_weight"):
        _need(getattr(h, name) >= 0, f"hyper.{name}", ">= 0", getattr(h, name))
    _need(rp.mode in MODES, "replay.mode", f"one of {MODES}", rp.mode)
    _need(0 <= rp.demo_share <= 1, "replay.demo_share", "in [0, 1]", rp.demo_share)
    _need(rp.n_step >= 1, "replay.n_step", "an integer >= 1", rp.n_step)
    _need(
        rp.capacity >= max(t.num_envs, t.batch_size),
        "replay.capacity",
        f"at least train.num_envs = {t.num_envs} and train.batch_size = {t.batch_size}",
        rp.capacity,
    )
    _need(rp.alpha >= 0, "replay.alpha", ">= 0", rp.alpha)
    _need(0 <= rp.beta <= 1, "replay.beta", "in [0, 1]", rp.beta)
    _need(rp.eps_agent > 0 and rp.eps_demo > 0, "replay.eps_agent / eps_demo", "> 0", (rp.eps_agent, rp.eps_demo))
    _need(b.learning_rate > 0, "bc.learning_rate", "> 0", b.learning_rate)
    _need(b.batch_size >= 1, "bc.batch_size", "an integer >= 1", b.batch_size)
    _need(b.max_steps >= 1, "bc.max_steps", "an integer >= 1", b.max_steps)
    _need(0 <= b.holdout < 1, "bc.holdout", "a fraction in [0, 1)", b.holdout)
    _need(b.check_every >= 1, "bc.check_every", "an integer >= 1", b.check_every)
    _need(b.patience >= 1, "bc.patience", "an integer >= 1", b.patience)
    for name in (f.name for f in dataclasses.fields(TeacherSection)):
        _need(getattr(cfg.teacher, name) >= 0, f"teacher.{name}", ">= 0", getattr(cfg.teacher, name))
    _need(e.episodes >= 1, "eval.episodes", "an integer >= 1", e.episodes)
    _need(is_change_margin(e.change_margin), "eval.change_margin", "a finite number >= 0", e.change_margin)
    for name in e.baselines:
        _need(name in (*POLICIES, TEACHER), "eval.baselines", f"names from {sorted([*POLICIES, TEACHER])}", name)
    for name in e.ensembles:
        _need(name in ENSEMBLE_RULES, "eval.ensembles", f"names from {list(ENSEMBLE_RULES)}", name)
    _need(len(set(e.ensembles)) == len(e.ensembles), "eval.ensembles", "no repeated rule", list(e.ensembles))
    _need(e.split in (*SPLITS, "custom"), "eval.split", f"one of {[*SPLITS, 'custom']}", e.split)
    _need(
        e.split == "custom" or e.seed == EvalSection.seed,
        "eval.seed",
        f'{EvalSection.seed} unless eval.split = "custom" (the splits have fixed seeds)',
        e.seed,
    )
    try:
        cfg.env.validate()
    except ValueError as err:
        raise ConfigError(f"[env]: {err}") from None
    for name, _ in cfg.scenario:
        _need(name in _SCENARIO_FIELDS, f"scenario.{name}", f"a field of EnvParams: {_SCENARIO_FIELDS}", name)
    for name, _ in cfg.randomize:
        _need(name in RANDOMIZABLE, f"scenario.randomize.{name}", f"one of {', '.join(RANDOMIZABLE)}", name)
    try:
        cfg.env_params().validate(cfg.env)
    except ValueError as err:
        raise ConfigError(f"[scenario]: {err}") from None
    # The network's three VALID stride-2 convolutions must leave at least one pixel.
    size = min(cfg.env.obs_height, cfg.env.obs_width)
    for _ in a.conv_features:
        size = (size - 3) // 2 + 1
    _need(
        size >= 1,
        "agent.conv_features",
        f"at most as many stride-2 layers as the {cfg.env.obs_height} x {cfg.env.obs_width} observation allows",
        list(a.conv_features),
    )


# --- reading -------------------------------------------------------------------------------
def _coerce(key: str, value: Any, default: Any) -> Any:
    """The TOML value as the type of the field's default, or a ConfigError."""
    if isinstance(default, bool):
        _need(isinstance(value, bool), key, "true or false", value)
        return value
    if isinstance(default, int):
        _need(isinstance(value, int) and not isinstance(value, bool), key, "an integer", value)
        return value
    if isinstance(default, float):
        _need(isinstance(value, (int, float)) and not isinstance(value, bool), key, "a number", value)
        _need(math.isfinite(value), key, "a finite number", value)
        return float(value)
    if isinstance(default, str):
        _need(isinstance(value, str), key, "a string", value)
        return value
    if isinstance(default, tuple):
        _need(isinstance(value, list), key, "a list", value)
        kinds = {type(x) for x in default} or {type(x) for x in value}
        for x in value:
            _need(type(x) in kinds or (int in kinds and isinstance(x, int)), key, f"a list of {kinds}", value)
        return tuple(value)
    raise ConfigError(f"{key}: unsupported field type {type(default).__name__}")  # pragma: no cover


def config_fields(cls) -> dict[str, dataclasses.Field]:
    """A section's keys: its dataclass's fields but those marked ``metadata={"config": False}``
    (what the code derives, e.g. D3QNConfig.num_actions from the env)."""
    return {f.name: f for f in dataclasses.fields(cls) if f.metadata.get("config", True)}


def _section(name: str, cls, table: dict) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"[{name}] must be a table, got {table!r}")
    fields = config_fields(cls)
    defaults = cls()
    values = {}
    for key, value in table.items():
        if key not in fields:
            raise ConfigError(f"unknown key {name}.{key}; allowed keys of [{name}]: {', '.join(fields)}")
        values[key] = _coerce(f"{name}.{key}", value, getattr(defaults, key))
    return cls(**values)


def from_dict(data: dict) -> Config:
    """A validated Config from a nested dict as TOML gives it."""
    known = set(SECTIONS) | {"scenario"}
    for name in data:
        if name not in known:
            raise ConfigError(f"unknown section [{name}]; allowed sections: {', '.join(sorted(known))}")
    sections = {name: _section(name, cls, data.get(name, {})) for name, cls in SECTIONS.items()}
    scenario = dict(data.get("scenario", {})) if isinstance(data.get("scenario", {}), dict) else data["scenario"]
    if not isinstance(scenario, dict):
        raise ConfigError(f"[scenario] must be a table, got {scenario!r}")
    randomize = scenario.pop("randomize", {})
    if not isinstance(randomize, dict):
        raise ConfigError(f"[scenario.randomize] must be a table of [low, high] ranges, got {randomize!r}")
    randomize = dict(randomize)
    for key in [k for k in scenario if k.startswith("randomize.")]:  # --set scenario.randomize.NAME=[lo, hi]
        randomize[key.removeprefix("randomize.")] = scenario.pop(key)
    items = []
    for key, value in scenario.items():
        _need(key in _SCENARIO_FIELDS, f"scenario.{key}", f"a field of EnvParams: {', '.join(_SCENARIO_FIELDS)}", key)
        _need(isinstance(value, (int, float)) and not isinstance(value, bool), f"scenario.{key}", "a number", value)
        _need(math.isfinite(value), f"scenario.{key}", "a finite number", value)
        whole = key in _INTEGER_SCENARIO_FIELDS
        if whole:
            _need(float(value).is_integer(), f"scenario.{key}", "a whole number", value)
        items.append((key, int(value) if whole else float(value)))
    ranges = []
    for key, pair in randomize.items():
        where = f"scenario.randomize.{key}"
        _need(key in RANDOMIZABLE, where, f"one of {', '.join(RANDOMIZABLE)}", key)
        number = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
        ok = isinstance(pair, list) and len(pair) == 2 and all(number(x) for x in pair) and pair[0] <= pair[1]
        _need(ok, where, "[low, high], two finite numbers with low <= high", pair)
        if key in _INTEGER_SCENARIO_FIELDS:
            _need(all(float(x).is_integer() for x in pair), where, "[low, high], two whole numbers", pair)
            ranges.append((key, (int(pair[0]), int(pair[1]))))
        else:
            ranges.append((key, (float(pair[0]), float(pair[1]))))
    return Config(scenario=tuple(sorted(items)), randomize=tuple(sorted(ranges)), **sections).validate()


def parse_override(text: str) -> tuple[str, str, Any]:
    """``section.key=value`` -> (section, key, value); the value is read as TOML, and as a
    plain string when it is not valid TOML (so ``demos.source=human_like`` works)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"override {text!r} must look like section.key=value")
    path, raw = text.split("=", 1)
    section, key = path.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, key, value


def _read_toml(path: str | os.PathLike, chain: tuple[str, ...] = (), saved: bool = False) -> dict:
    """The file's tables, on top of those of its ``base = "other.toml"`` (a path relative
    to the file) if it names one: a config that only says how it differs from another.
    A ``format_version`` other than FORMAT_VERSION is refused; ``saved`` (a file jaxlc
    wrote) requires one."""
    where = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file {where!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"config file {where!r} is not valid TOML: {err}") from None
    except OSError as err:  # a directory, no permission
        raise ConfigError(f"config file {where!r} cannot be read: {err.strerror}") from None
    version = data.pop("format_version", None)
    if (saved or version is not None) and version != FORMAT_VERSION:
        fix = "train a new run, or use the jaxlc that wrote it"
        raise ConfigError(other_format(where, "config file", version, FORMAT_VERSION, __version__, fix))
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{where}: base must be the path of another config file, got {base!r}")
    base_path = os.path.normpath(os.path.join(os.path.dirname(where), base))
    if base_path in chain + (os.path.normpath(where),):
        raise ConfigError(f"{where}: base {base!r} leads back to a file already in the chain {list(chain)}")
    try:
        merged = _read_toml(base_path, chain + (os.path.normpath(where),))
    except ConfigError as err:
        raise ConfigError(f"{where}: base {base!r}: {err}") from None
    for name, table in data.items():
        if isinstance(table, dict) and isinstance(merged.get(name), dict):
            merged[name] = {**merged[name], **table}
        else:
            merged[name] = table
    return merged


CONFIG_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "configs")  # package data


def builtin_configs() -> tuple[str, ...]:
    """The names of the configs that ship with jaxlc (``--config quick``)."""
    return tuple(sorted(f[:-5] for f in os.listdir(CONFIG_DIR) if f.endswith(".toml")))


def config_path(name_or_path: str | os.PathLike) -> str:
    """A config file's path: a built-in config's name (``quick``), or a path, which has a
    separator or ends in ``.toml`` (``my.toml``, ``./smoke``). Names resolve before paths, so a
    folder or file named like a built-in config does not hide it; ``quick.toml``, where no such
    file exists, is the built-in one."""
    where = os.fspath(name_or_path)
    bare = not any(s in where for s in (os.sep, os.altsep) if s)
    name = where.removesuffix(".toml")
    if bare and (name == where or not os.path.exists(where)) and name in builtin_configs():
        return os.path.join(CONFIG_DIR, f"{name}.toml")
    if bare and name == where:
        raise ConfigError(
            f"config {where!r} is not a built-in config ({', '.join(builtin_configs())}); "
            "a config file's path has a separator or ends in .toml"
        )
    if os.path.isdir(where):
        raise ConfigError(f"config {where!r} is a folder: expected a TOML file or a built-in config name")
    if not os.path.isfile(where):
        raise ConfigError(f"config file {where!r} does not exist")
    return where


def _set(data: dict, text: str) -> None:
    section, key, value = parse_override(text)
    data.setdefault(section, {})
    if not isinstance(data[section], dict):
        raise ConfigError(f"override {text!r}: [{section}] is not a table")
    data[section][key] = value


def load_config(
    path: str | os.PathLike | None = None, overrides: list[str] | tuple[str, ...] = (), saved: bool = False
) -> Config:
    """Read a TOML file or built-in config (None: the defaults, the same as "default"),
    apply ``section.key=value`` overrides, validate. ``saved``: the file is one jaxlc wrote
    (a run's config.toml), which must be of FORMAT_VERSION."""
    data: dict = {} if path is None else _read_toml(config_path(path), saved=saved)
    for text in overrides:
        _set(data, text)
    try:
        return from_dict(data)
    except ConfigError as err:
        where = os.fspath(path) if path is not None else "the defaults"
        raise ConfigError(f"{where}: {err}") from None


def apply_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """``cfg`` with ``section.key=value`` overrides applied, validated."""
    data = to_dict(cfg)
    for text in overrides:
        _set(data, text)
    return from_dict(data)


def to_dict(cfg: Config) -> dict:
    """The config as the nested dict TOML (and JSON) give: tuples as lists; ``from_dict`` reads it back."""
    out = {
        name: {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in ((k, getattr(getattr(cfg, name), k)) for k in config_fields(cls))
        }
        for name, cls in SECTIONS.items()
    }
    out["scenario"] = dict(cfg.scenario)
    if cfg.randomize:
        out["scenario"]["randomize"] = {k: list(v) for k, v in cfg.randomize}
    return out


# --- writing -------------------------------------------------------------------------------
def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int) and abs(value) >= 10_000:
        return f"{value:_}"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


@functools.cache
def field_comments(cls) -> dict[str, tuple[list[str], str]]:
    """Each field's comment in the class's source: the lines just above it, and the one at
    the end of its line (``dumps_toml`` writes them around the key); {} without source."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):  # pragma: no cover - no source (a frozen app)
        return {}
    comments = {
        t.start[0]: t.string.lstrip("#").strip()
        for t in tokenize.generate_tokens(io.StringIO(source).readline)
        if t.type == tokenize.COMMENT
    }
    comments = {row: c for row, c in comments.items() if not c.startswith(("fmt:", "noqa", "pragma"))}
    lines = source.splitlines()
    out = {}
    for node in ast.parse(inspect.cleandoc(source) if source[:1].isspace() else source).body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            above, row = [], node.lineno - 1
            while row in comments and lines[row - 1].lstrip().startswith("#"):
                above.insert(0, comments[row])
                row -= 1
            out[node.target.id] = (above, comments.get(node.end_lineno, ""))
    return out


HEADER = """# A resolved jaxlc config: every field, with what it does. `jaxlc config [--config NAME|FILE]
# [--set section.key=value ...]` prints one, and `--config` this file loads it back. The
# defaults are the sections' dataclasses (jaxlc/config.py's, and EnvConfig, D3QNConfig and
# BCHyper): configs/default.toml is `jaxlc config` of them, and every other config says only
# how it differs."""


def dumps_toml(cfg: Config, header: str = HEADER) -> str:
    """Every field of ``cfg`` as TOML, each with its comment from the dataclass source."""
    lines = header.splitlines()
    lines += ["# The layout of this file: jaxlc refuses one of another format.", f"format_version = {FORMAT_VERSION}"]
    classes = {**SECTIONS, "scenario": None}
    for name, table in to_dict(cfg).items():
        cls = classes[name]
        lines.append(f"\n[{name}]")
        doc = inspect.getdoc(cls) if cls is not None else None
        if name == "scenario":
            doc = "EnvParams overrides (jaxlc.sim.params), SI units: m, s, m/s"
        lines += [f"# {line}".rstrip() for line in (doc or "").splitlines()]
        notes = field_comments(cls) if cls is not None else {}
        randomize = table.pop("randomize", None) if name == "scenario" else None
        for k, v in table.items():
            above, after = notes.get(k, ([], ""))
            lines += [f"# {c}".rstrip() for c in above]
            lines.append(f"{k} = {_toml_value(v)}" + (f"  # {after}" if after else ""))
        if randomize:
            lines += [
                "\n[scenario.randomize]",
                "# Drawn anew at every reset: [low, high] (jaxlc.sim.params.ScenarioRanges)",
            ]
            lines += [f"{k} = {_toml_value(v)}" for k, v in randomize.items()]
    return "\n".join(lines) + "\n"


def dump_toml(cfg: Config, path: str | os.PathLike) -> None:
    write_text(path, dumps_toml(cfg))
