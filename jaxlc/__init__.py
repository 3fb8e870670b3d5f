"""jaxlc: lane-change decision making with demonstration-aided D3QN, all in JAX."""

from jaxlc import actions
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.idm import IDMParams
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EnvState, VehicleState

__version__ = "0.1.0"


def load_policy(path):
    """An exported policy (``<run>/policies/<method>_seed<seed>.msgpack``): its network,
    environment and ``policy`` for the rollout code (``jaxlc.policy_file.load_policy``)."""
    from jaxlc.policy_file import load_policy as load

    return load(path)


__all__ = [
    "EnvConfig", "EnvParams", "EnvState", "IDMParams", "LaneChangeEnv", "VehicleState", "__version__", "actions",
    "load_policy",
]  # fmt: skip
