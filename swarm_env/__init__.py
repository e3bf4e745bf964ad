"""swarm_env: nonholonomic robot swarms with real dynamics and the paper's DPD + PD controller."""

from .core import SCENARIOS, SwarmConfig, SwarmState
from .env import SwarmParallelEnv, env, make_task, parallel_env, raw_env, register_envs
from .params import DPDParams, MotorParams, PDParams, RobotParams, SimParams, SwarmParams
from .sensing import SensorNoise
from .sim import Trajectory, simulate, simulate_batch
from .task import ObsLayout, Randomization, RewardParams, TaskParams

register_envs()

__version__ = "0.1.0"

__all__ = [
    "SwarmParallelEnv",
    "parallel_env",
    "env",
    "raw_env",
    "make_task",
    "register_envs",
    "ObsLayout",
    "Randomization",
    "RewardParams",
    "TaskParams",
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
