"""A self-contained run of the batched simulator under random actions (the `rap simulate` command)."""

from __future__ import annotations

import time

import numpy as np

from rap.sim.generic import make_batch
from rap.util.errors import UserError
from rap.util.progress import progress_bar
from rap.util.text import counted


def simulate_random(robot: str, *, num_envs: int, steps: int, num_threads: int | None = None,
                    adversary: bool = True, seed: int = 0) -> str:
    """Step `num_envs` envs for `steps` agent steps with uniform random agent (and adversary) actions.

    Returns a one-line summary: env steps per second and the mean return of the episodes that finished.
    """
    if steps < 1:
        raise UserError(f"--steps must be >= 1, got {steps}")
    sim = make_batch(robot, num_envs, num_threads=num_threads, seed=seed)
    sim.reset()
    rng = np.random.default_rng(seed)
    returns = []
    start = time.perf_counter()
    with progress_bar(total=steps * num_envs, unit="step", unit_scale=True,
                      desc=f"{robot} x{num_envs}") as bar:
        for _ in range(steps):
            agent = rng.uniform(-1, 1, size=(num_envs, sim.action_dim))
            adv = rng.uniform(-1, 1, size=(num_envs, sim.action_dim)) if adversary else None
            result = sim.step(agent, adv)
            returns.extend(result.episode_return[result.done])
            bar.update(num_envs)
    elapsed = time.perf_counter() - start
    sim.close()
    mean_return = f"{np.mean(returns):.1f}" if returns else "n/a"
    return (f"{robot}: {steps * num_envs} env steps in {elapsed:.2f} s = {steps * num_envs / elapsed:,.0f} "
            f"steps/s; {counted(len(returns), 'episode')} finished, mean return {mean_return}")
