"""A sweep from a config: every (method, seed) member of D3QN training, as the core's inputs.

    sweep = build_sweep(cfg, demo_set)
    state, logs = jax.jit(sweep.make_train())(*sweep.inputs())   # all of it in one call, or:
    state = sweep.init()                       # stacked MemberState, leading axis = members
    state, logs = sweep.chunk(state)           # chunk_steps vector steps of every member

``build_sweep`` turns the run's config into the compiled core's static ``Program`` and
per-member ``MemberHyper`` (``jaxlc.core.train_d3qn``); the core never sees the config.

Members are ordered method-major: ``sweep.members[i] = (method, seed)``. Member keys
are ``PRNGKey(seed)``, so ``d3qn_demo`` and ``d3qn`` of one seed start from the same
network weights and the same first scenarios (a paired comparison), and different
seeds differ. All members share one demonstration store (vanilla members sample none
of it: their demo share is 0). With several local devices the member axis is sharded
over them (``jaxlc.harness.devices``): still one program.

An ablation is the same sweep with ``Variant`` arms instead of methods: each arm is a
d3qn_demo member with some ``MemberHyper`` fields changed (demo share, number of demo
episodes, sampling, or overrides of the traced [hyper] and [teacher] config sections),
``members[i] = (arm name, seed)``, all arms in one program.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc import replay
from jaxlc.config import DEMO_METHODS, Config, apply_overrides, parse_override
from jaxlc.core import train_d3qn as core
from jaxlc.core.train_d3qn import MemberHyper, MemberState, Program, StepLog
from jaxlc.harness import hosts
from jaxlc.harness.devices import member_shardings
from jaxlc.sim.params import EnvParams


def make_program(cfg: Config, teacher: bool = False) -> Program:
    """The static program of cfg; ``teacher``: label agent transitions with the expert's
    action and add the teacher margin loss (a member's weight may still be 0)."""
    t, r = cfg.train, cfg.replay
    env = cfg.make_env()
    h, w, k = env.observation_shape
    buffer = replay.ReplayConfig(
        capacity=r.capacity,
        num_envs=t.num_envs,
        obs_height=h,
        obs_width=w,
        frame_stack=k,
        prioritized=r.mode == "prioritized",
    )
    agent = dataclasses.replace(cfg.agent_config(), teacher_margin=teacher)
    return Program(
        env=env,
        agent=agent,
        replay=buffer.validate(),
        batch_size=t.batch_size,
        mode=r.mode,
        n_step=r.n_step,
        updates_per_step=t.updates_per_step,
        chunk_steps=t.chunk_steps,
    )


# The config sections whose values are traced (one per member): an arm may change them.
TRACED_SECTIONS = ("hyper", "teacher")


@dataclasses.dataclass(frozen=True)
class Variant:
    """One arm of an ablation: a d3qn_demo member with these changes.

    demo_share, alpha, beta: MemberHyper values; pool_share: sample uniformly over
    demos + agent data; demo_episodes: use only the first that many demo episodes;
    overrides: ``section.key=value`` overrides of the traced sections (``TRACED_SECTIONS``:
    [hyper], and [teacher], the expert that labels agent transitions), applied to the
    config; the member's D3QNHyper and teacher come from the config so changed."""

    name: str
    demo_share: float | None = None
    pool_share: bool | None = None
    demo_episodes: int | None = None
    alpha: float | None = None
    beta: float | None = None
    overrides: tuple[str, ...] = ()

    def sets(self, key: str) -> bool:
        """Whether one of the overrides sets ``section.key``."""
        return any(".".join(parse_override(text)[:2]) == key for text in self.overrides)


def arm_config(cfg: Config, variant: Variant) -> Config:
    """cfg with the variant's overrides of the traced sections applied (validated)."""
    for text in variant.overrides:
        section, key, _ = parse_override(text)
        if section not in TRACED_SECTIONS:
            raise ValueError(
                f"variant {variant.name!r}: {section}.{key} is not in a traced section "
                f"({', '.join(TRACED_SECTIONS)}); it cannot differ between the members of one program"
            )
    return apply_overrides(cfg, variant.overrides) if variant.overrides else cfg


def member_hyper(cfg: Config, method: str, demo_set=None, variant: Variant | None = None) -> MemberHyper:
    r = cfg.replay
    f = lambda v: jnp.asarray(v, jnp.float32)
    v = variant or Variant(method)
    share = r.demo_share if method in DEMO_METHODS else 0.0
    demo_limit = 0 if demo_set is None else demo_set.num_transitions
    if v.demo_episodes is not None:
        available = 0 if demo_set is None else demo_set.num_episodes
        if not 0 <= v.demo_episodes <= available:
            raise ValueError(f"variant {v.name!r} asks for {v.demo_episodes} demo episodes; the run has {available}")
        demo_limit = int(demo_set.lengths[: v.demo_episodes].sum())
    pick = lambda value, default: default if value is None else value
    arm_cfg = arm_config(cfg, v)
    # The schedules' fractions as counts of this run (a member that samples demos pre-trains).
    d3qn_hyper = arm_cfg.hyper_params(pretrained=pick(v.demo_share, share) > 0)
    # The teacher's labels are d3qn_dagger's alone, unless an arm gives them a weight itself.
    if method != "d3qn_dagger" and not v.sets("hyper.teacher_margin_weight"):
        d3qn_hyper = d3qn_hyper.replace(teacher_margin_weight=f(0.0))
    return MemberHyper(
        d3qn=d3qn_hyper,
        demo_share=f(pick(v.demo_share, share)),
        pool_share=jnp.asarray(pick(v.pool_share, r.mode == "uniform"), jnp.bool_),
        demo_limit=jnp.asarray(demo_limit, jnp.int32),
        alpha=f(pick(v.alpha, r.alpha)),
        beta=f(pick(v.beta, r.beta)),
        eps_agent=f(r.eps_agent),
        eps_demo=f(r.eps_demo),
        teacher=arm_cfg.teacher_params(),
    )


def member_key(seed: int) -> jax.Array:
    return jax.random.PRNGKey(seed)


# The core's sweep functions, jitted. Module-level, so every sweep of one Program shares the
# compiled programs; a chunk donates its input state's buffers.
init_members = jax.jit(core.init_members, static_argnames=("program",))
run_members = jax.jit(core.run_members, static_argnames=("program", "learn", "num_steps"), donate_argnums=0)
pretrain_members = jax.jit(
    core.pretrain_members, static_argnames=("program", "num_updates", "members"), donate_argnums=0
)


@dataclasses.dataclass
class Sweep:
    cfg: Config
    program: Program
    members: list[tuple[str, int]]  # (method, seed), method-major
    hyper: MemberHyper  # stacked, leading axis = members
    demos: replay.DemoStore
    env_params: EnvParams
    member_sharding: Any = None  # NamedSharding of the member axis over all devices, or None

    @property
    def size(self) -> int:
        return len(self.members)

    @property
    def num_devices(self) -> int:
        return 1 if self.member_sharding is None else len(self.member_sharding.mesh.devices.flat)

    def keys(self) -> jax.Array:
        """(members, 2) the members' keys, placed on the member sharding."""
        keys = jnp.stack([member_key(seed) for _, seed in self.members])
        return keys if self.member_sharding is None else jax.device_put(keys, self.member_sharding)

    def inputs(self) -> tuple:
        """``make_train()``'s arguments: (keys, hyper, env_params, demos)."""
        return self.keys(), self.hyper, self.env_params, self.demos

    def make_train(self):
        """The config's whole training as one function of ``inputs()`` (``core.make_train``):
        pre-training, warm-up and every chunk, for ``jax.jit``. The harness's loop runs the
        same steps chunk by chunk instead, with logs and checkpoints between them."""
        return core.make_train(
            self.program,
            self.cfg.num_chunks,
            self.cfg.warmup_steps,
            self.cfg.train.pretrain_updates,
            self.pretrained_members,
        )

    def init(self) -> MemberState:
        state = init_members(self.keys(), self.env_params, self.demos, self.program)
        # Committed to its device(s) like a state restored from a checkpoint, so that a
        # resumed run (and a trained run's evaluation) reuses the compiled programs: jit
        # lowers committed and uncommitted inputs to different programs.
        return jax.device_put(state, self.member_sharding or jax.local_devices()[0])

    @property
    def pretrained_members(self) -> tuple[int, ...]:
        """Indices of the members that pre-train (train.pretrain_updates): those that sample demos."""
        if self.cfg.train.pretrain_updates == 0:
            return ()
        return tuple(int(i) for i in np.flatnonzero(hosts.to_host(self.hyper.demo_share) > 0))

    def pretrain(self, state: MemberState, num_updates: int) -> tuple[MemberState, jax.Array]:
        """``num_updates`` pre-training updates of ``pretrained_members`` on the demonstrations
        alone; call before the first env step (the buffers must be empty). Returns the state and
        the losses (len(pretrained_members), num_updates)."""
        members = self.pretrained_members
        if not members:
            raise ValueError("no member pre-trains (train.pretrain_updates = 0, or no member samples demos)")
        state, losses = pretrain_members(state, self.hyper, self.demos, self.program, num_updates, members)
        return jax.device_put(state, self.member_sharding or jax.local_devices()[0]), losses

    def warmup(self, state: MemberState) -> tuple[MemberState, StepLog]:
        """``cfg.warmup_steps`` vector steps without updates (fills the buffers)."""
        if self.cfg.warmup_steps == 0:
            raise ValueError("no warm-up configured (train.learning_starts = 0)")
        return run_members(state, self.hyper, self.env_params, self.demos, self.program, False, self.cfg.warmup_steps)

    def chunk(self, state: MemberState) -> tuple[MemberState, StepLog]:
        """``train.chunk_steps`` vector steps with updates, every member at once."""
        return run_members(state, self.hyper, self.env_params, self.demos, self.program, True, self.program.chunk_steps)


def build_sweep(cfg: Config, demo_set=None, variants: list[Variant] | None = None) -> Sweep:
    """The sweep of cfg's RL methods x seeds (or of ``variants`` x seeds); ``demo_set``
    (a DemoSet) feeds d3qn_demo and d3qn_dagger. The program labels agent transitions with
    the teacher's action only if some member gives the teacher loss a weight."""
    if variants is not None:
        names = [v.name for v in variants]
        if not variants or len(set(names)) != len(names):
            raise ValueError(f"variants need distinct names, got {names}")
        arms = {v.name: ("d3qn_demo", v) for v in variants}
    else:
        arms = {m: (m, None) for m in cfg.rl_methods}
    members = [(a, s) for a in arms for s in cfg.seeds]
    if not members:
        raise ValueError("the config has no RL method (run.methods holds only 'bc')")
    wanting = sorted({method for method, _ in arms.values() if method in DEMO_METHODS})
    if wanting and (demo_set is None or demo_set.num_transitions == 0):
        raise ValueError(f"{' and '.join(wanting)} need demonstrations, got none")
    demo_set = demo_set if wanting else None
    hyper = jax.tree.map(
        lambda *xs: jnp.stack(xs), *[member_hyper(cfg, arms[a][0], demo_set, arms[a][1]) for a, _ in members]
    )
    program = make_program(cfg, teacher=bool(np.any(np.asarray(hyper.d3qn.teacher_margin_weight) > 0)))
    demos = replay.demo_store_from(demo_set, program.replay)
    env_params = cfg.env_params()
    shard, replicated = member_shardings(len(members), cfg.train.shard_members)
    if shard is not None:
        hyper = jax.device_put(hyper, shard)
        demos, env_params = jax.device_put((demos, env_params), replicated)
    return Sweep(
        cfg=cfg,
        program=program,
        members=members,
        hyper=hyper,
        demos=demos,
        env_params=env_params,
        member_sharding=shard,
    )
