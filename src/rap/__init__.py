"""rap: robust reinforcement learning with adversarial populations (RAP, Vinitsky et al. 2020).

Importing rap registers the Gymnasium ids `rap/Hopper-v5`, `rap/HalfCheetah-v5` and `rap/Ant-v5` (by entry-point
strings, so that `import rap` loads neither MuJoCo nor JAX).
"""

__version__ = "0.1.0"

# Gymnasium id -> robot name; tests keep this in step with rap.envs.robots.ROBOTS
GYMNASIUM_IDS = {"rap/Hopper-v5": "hopper", "rap/HalfCheetah-v5": "halfcheetah", "rap/Ant-v5": "ant"}


def register_envs() -> None:
    """Register rap's Gymnasium ids (idempotent)."""
    import gymnasium

    for env_id, robot in GYMNASIUM_IDS.items():
        if env_id not in gymnasium.registry:
            # the time limit lives in the simulator (truncated is its own flag), so Gymnasium adds no TimeLimit
            gymnasium.register(id=env_id, entry_point="rap.sim.gym_api:RapEnv",
                               vector_entry_point="rap.sim.gym_api:RapVectorEnv", kwargs={"robot": robot},
                               disable_env_checker=True, order_enforce=False)


register_envs()
