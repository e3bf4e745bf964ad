"""swarm_env: nonholonomic robot swarms with real dynamics and the paper's DPD + PD controller."""

from .core import SCENARIOS, SwarmConfig, SwarmState
from .params import DPDParams, MotorParams, PDParams, RobotParams, SimParams, SwarmParams
from .sensing import SensorNoise
from .sim import Trajectory, simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "SCENARIOS",
    "SwarmConfig",
    "SwarmState",
    "DPDParams",
    "MotorParams",
    "PDParams",
    "RobotParams",
    "SimParams",
    "SwarmParams",
    "SensorNoise",
    "Trajectory",
    "simulate",
    "simulate_batch",
]
