"""rap: robust reinforcement learning with adversarial populations (RAP, Vinitsky et al. 2020).

Importing rap registers the Gymnasium ids `rap/Hopper-v5`, `rap/HalfCheetah-v5` and `rap/Ant-v5`.
"""

__version__ = "0.1.0"

from rap.sim.gym_api import register_envs as _register_envs

_register_envs()
