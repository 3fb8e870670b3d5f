"""Replay buffer for D3QN with demonstrations: frames stored once, stacks rebuilt by index.

    config = ReplayConfig(capacity=100_000, num_envs=16)
    demos = demo_store_from(demoset, config)            # or demo_store_from(None, config)
    state = init(config, first_obs, demos)              # first_obs (N, H, W, K) from env.reset
    state = add(state, action, reward, terminated, truncated, info["final_observation"], next_obs)
    batch = sample(key, state, demos, 64, "ratio", demo_share=0.25, gamma=0.99, n_step=3)
    state = update_priorities(state, batch.is_demo, batch.env, batch.index, td_error, alpha=0.6)

Nothing here is jitted: jit (with batch_size, mode, n_step static) and vmap at the call
site. See ``store`` for the layout and ``sample`` for the modes.
"""

from jaxlc.replay.sample import MODES, Batch, gather, natural_demo_share, sample, update_priorities
from jaxlc.replay.store import (
    DemoStore,
    ReplayConfig,
    ReplayState,
    add,
    bytes_per_transition,
    demo_store_from,
    init,
    num_valid,
    slot_to_transition,
    valid_mask,
)

__all__ = [
    "MODES",
    "Batch",
    "DemoStore",
    "ReplayConfig",
    "ReplayState",
    "add",
    "bytes_per_transition",
    "demo_store_from",
    "gather",
    "init",
    "natural_demo_share",
    "num_valid",
    "sample",
    "slot_to_transition",
    "update_priorities",
    "valid_mask",
]
