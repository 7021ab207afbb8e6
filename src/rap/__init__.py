"""rap: robust reinforcement learning with adversarial populations (RAP, Vinitsky et al. 2020).

Importing rap registers the Gymnasium ids `rap/Hopper-v5`, `rap/HalfCheetah-v5`, `rap/Ant-v5`, `rap/Walker2d-v5`,
`rap/Swimmer-v5` and `rap/Humanoid-v5` (by entry-point strings, so that `import rap` loads neither MuJoCo nor JAX).
"""

__version__ = "0.1.0"

# Gymnasium id -> robot name, in the order of rap.envs.robots.ROBOTS; tests keep the two in step
GYMNASIUM_IDS = {"rap/Hopper-v5": "hopper", "rap/HalfCheetah-v5": "halfcheetah", "rap/Ant-v5": "ant",
                 "rap/Walker2d-v5": "walker2d", "rap/Swimmer-v5": "swimmer", "rap/Humanoid-v5": "humanoid"}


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
