"""The batched simulator (no learning framework): N envs of one robot stepped together in C."""

from rap.sim.batched import BatchStep, RobotBatch
from rap.sim.gym_api import RapEnv, RapVectorEnv, register_envs

__all__ = ["BatchStep", "RapEnv", "RapVectorEnv", "RobotBatch", "register_envs"]
