"""swarm_env: nonholonomic robot swarms with real dynamics and the paper's DPD + PD controller.

Layout (each module says its one job in its first line): ``params`` (physical and
controller parameters) → ``dynamics``, ``contact``, ``sensing``, ``controllers``,
``rewards`` (the compiled equations) → ``kernel`` (the fused control period) → ``engine`` (the pure
``control_period``) → ``batched`` → ``parallel`` (PettingZoo) and ``vec_env`` (SB3);
``config`` holds every option, ``observation`` the observation layout, ``sim`` the
simulator and its trajectories, ``metrics`` the metrics of ``docs/model.md``, ``strict_json``
the one JSON encoder of every file written (``null``, never ``NaN``).
"""

from .config import (
    SCENARIOS,
    Randomization,
    RewardParams,
    SensorNoise,
    SwarmConfig,
    TaskParams,
    make_task,
    option_names,
)
from .engine import SwarmState, control_period, initial_state
from .observation import ObsLayout
from .parallel import UNDEFINED, SwarmParallelEnv, env, parallel_env, raw_env, register_envs
from .params import DPDParams, MotorParams, PDParams, PhysicsParams, RobotParams, SimParams, SwarmParams
from .sim import Trajectory, simulate, simulate_batch

register_envs()

#: the package version, and the distribution's: pyproject.toml reads it from here ([tool.setuptools.dynamic])
__version__ = "0.2.0"

__all__ = [
    "SwarmParallelEnv",
    "UNDEFINED",
    "parallel_env",
    "env",
    "raw_env",
    "make_task",
    "option_names",
    "register_envs",
    "ObsLayout",
    "Randomization",
    "RewardParams",
    "SensorNoise",
    "TaskParams",
    "SCENARIOS",
    "SwarmConfig",
    "SwarmState",
    "control_period",
    "initial_state",
    "DPDParams",
    "MotorParams",
    "PDParams",
    "PhysicsParams",
    "RobotParams",
    "SimParams",
    "SwarmParams",
    "Trajectory",
    "simulate",
    "simulate_batch",
]
