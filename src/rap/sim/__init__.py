"""The batched simulator (no learning framework): N envs of one robot stepped together in C."""

from rap.sim.batched import BatchStep, RobotBatch
from rap.sim.generic import GenericBatch, make_batch
from rap.sim.gym_api import RapEnv, RapVectorEnv, register_envs

__all__ = ["BatchStep", "GenericBatch", "RapEnv", "RapVectorEnv", "RobotBatch", "make_batch", "register_envs"]
