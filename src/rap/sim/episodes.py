"""Seeded episodes that any two evaluations can share: the initial states and the per-episode action noise.

Episode e of a seeded evaluation starts from the e-th state of the robot's own reset under that seed, and, with
sampled actions, meets the e-th row of a standard normal draw at every step, whichever other episodes run beside
it. `rap.eval.runner` evaluates suites this way (its module docstring), and `rap.train.validation` validates a
training run's agent the same way, so that the training's validation return is the mean return that `rap eval`
gives the exported agent on the same cells and seed.
"""

from __future__ import annotations

import numpy as np

from rap.envs.robots import RobotSpec
from rap.sim.generic import make_batch

__all__ = ["action_noise_streams", "episode_seeds", "initial_states"]


def episode_seeds(seed: int) -> tuple[int, int, int]:
    """Independent seeds for the initial states, the action sampling and the noise suite's noise, all from the
    one evaluation seed (the first two are what they were before the third existed: spawned children are
    indexed)."""
    initial_seed, action_seed, noise_seed = (int(child.generate_state(1)[0])
                                             for child in np.random.SeedSequence(seed).spawn(3))
    return initial_seed, action_seed, noise_seed


def action_noise_streams(action_seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The agent's and the adversaries' standard normal streams, both from the evaluation's action seed: each
    step draws `[E, A]` from each (E episodes per case), so that an episode's noise is a function of its index
    and the seed alone."""
    agent, adversary = np.random.SeedSequence(action_seed).spawn(2)
    return np.random.default_rng(agent), np.random.default_rng(adversary)


def initial_states(robot: RobotSpec, num_episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`num_episodes` initial states from the simulator's own reset: qpos `[E, nq]`, qvel `[E, nv]`."""
    sim = make_batch(robot, num_episodes, seed=seed, num_threads=1)
    sim.reset()
    states = sim.physics.qpos.copy(), sim.physics.qvel.copy()
    sim.close()
    return states
