"""jaxlc: lane-change decision making with demonstration-aided D3QN, all in JAX."""

from jaxlc import actions
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.idm import IDMParams
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EnvState, VehicleState

__version__ = "0.1.0"


def __getattr__(name: str):
    """``jaxlc.load_policy``: read an exported policy (``<run>/policies/<method>_seed<seed>.msgpack``,
    jaxlc.harness.policy_file), imported on first use so that ``import jaxlc`` stays light."""
    if name == "load_policy":
        from jaxlc.harness.policy_file import load_policy

        return load_policy
    raise AttributeError(f"module 'jaxlc' has no attribute {name!r}")


__all__ = [
    "EnvConfig",
    "EnvParams",
    "EnvState",
    "IDMParams",
    "LaneChangeEnv",
    "VehicleState",
    "__version__",
    "actions",
    "load_policy",
]
