"""jaxlc: lane-change decision making with demonstration-aided D3QN, all in JAX."""

from jaxlc import actions
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.idm import IDMParams
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EnvState, VehicleState

__version__ = "0.1.0"

__all__ = ["LaneChangeEnv", "EnvConfig", "EnvParams", "EnvState", "VehicleState", "IDMParams", "actions", "__version__"]
