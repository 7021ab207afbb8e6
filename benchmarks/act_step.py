"""Cost of one compiled rollout step (`rap.train.loop.rollout_step`): the agent and an adversary population act
on a batch of envs in one call, packed outputs fetched to the host. The step runs the policies only (the values
are taken after the rollout, `rap.train.learner.Learner.values`) on host-drawn noise.

Compares, in one process each (the dispatch mode is a process-wide JAX setting, so each mode runs in its own
subprocess of this script):

- JAX's asynchronous CPU dispatch off (what rap sets in `rap/nets/__init__.py`) against on (JAX's default);
- for a population of P adversaries, P in {1, 3, 11}: every member evaluated on every env and each env's row
  kept (what rap does: `rap.train.learner.act_members` through `rollout_step`) against gathering each env's
  member weights first, then one product per env (an alternative design, written here).

Microseconds per step, median of `--repeats` blocks of `--steps` calls, Hopper's sizes (14-d observation, 3-d
action), 32 envs unless `--num-envs`.

    python benchmarks/act_step.py [--num-envs 32] [--steps 500] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def measure(async_dispatch: bool, num_envs: int, steps: int, repeats: int) -> dict:
    import jax
    jax.config.update("jax_cpu_enable_async_dispatch", async_dispatch)
    import jax.numpy as jnp
    import numpy as np

    from rap.nets import PolicySpec, init_population_policy, init_population_value, mlp_forward
    from rap.train.loop import rollout_step

    jax.config.update("jax_cpu_enable_async_dispatch", async_dispatch)  # rap.nets set it on import
    spec = PolicySpec(14, 3)
    rng = np.random.default_rng(0)

    def learner(members):
        params = {"policy": init_population_policy(spec, members, rng),
                  "value": init_population_value(spec, members, rng)}
        return (jax.tree_util.tree_map(jnp.asarray, params), jnp.zeros((members, 14)), jnp.ones((members, 14)))

    @jax.jit
    def gathered_step(params, obs, members, noise):
        """The alternative: each env's member weights gathered, then one batched product per env."""
        policy = jax.tree_util.tree_map(lambda x: x[members], params["policy"])
        mean = jax.vmap(lambda p, x: mlp_forward(p["net"], x))(policy, obs)
        actions = mean + jnp.exp(policy["log_std"]) * noise
        return jnp.concatenate([actions, mean], 1)

    out = {}
    obs = rng.normal(size=(num_envs, 14)).astype(np.float32)
    noise = rng.standard_normal((num_envs, 3), dtype=np.float32)  # drawn on the host, as rap does
    for members in (1, 3, 11):
        adversaries = learner(members)
        assignment = rng.integers(members, size=num_envs).astype(np.int32)
        args = (((*adversaries, assignment),), obs)

        def compiled_step(noise):
            return np.asarray(rollout_step((spec,), *args, noise))

        def gather_step(noise):
            return np.asarray(gathered_step(adversaries[0], obs, assignment, noise))

        for name, step in (("all members", compiled_step), ("gathered", gather_step)):
            step(noise)
            blocks = []
            for _ in range(repeats):
                start = time.perf_counter()
                for _ in range(steps):
                    step(noise)
                blocks.append(1e6 * (time.perf_counter() - start) / steps)
            out[f"P={members} {name}"] = float(np.median(blocks))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--mode", choices=["sync", "async"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mode:
        print(json.dumps(measure(args.mode == "async", args.num_envs, args.steps, args.repeats)))
        return
    results = {}
    for mode in ("sync", "async"):
        command = [sys.executable, os.path.abspath(__file__), "--mode", mode, "--num-envs", str(args.num_envs),
                   "--steps", str(args.steps), "--repeats", str(args.repeats)]
        results[mode] = json.loads(subprocess.run(command, capture_output=True, text=True, check=True)
                                   .stdout.strip().splitlines()[-1])
    print(f"# act_step: {args.num_envs} envs, a population of P adversaries acting in one compiled step: all "
          f"members on every env vs gathered weights; us per step, median of {args.repeats} x {args.steps}")
    print(f"{'variant':<22} {'sync dispatch':>14} {'async dispatch':>15}")
    for name in results["sync"]:
        print(f"{name:<22} {results['sync'][name]:>14.0f} {results['async'][name]:>15.0f}")


if __name__ == "__main__":
    main()
