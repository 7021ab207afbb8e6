"""Cost of one learner's PPO update: the compiled update (JAX) against the previous implementation (PyTorch).

The new update is `rap.train.learner.Learner.update`, one compiled call (`rap.ppo.ppo_update`). The baseline is
`Learner.update` of commit 805310c, the last PyTorch learning core (eager ops, hand-derived gradients, fused
Adam), checked out by this script with `git worktree` into a temporary folder and run in a subprocess of the same
interpreter (it needs torch: `pip install torch==2.13.0`, the CPU build; without it only the new update is
timed). Both learners get the same batch shapes: N samples of a 14-d observation and 3-d action (Hopper with
the previous-action observation), P members with equal shares interleaved at random, 64x64 tanh networks.

Configurations: the `fast` preset's update (N = 2048, minibatches of 64, 10 epochs) for P = 1, 3, 11, and the
`paper` preset's (N = 100,000, minibatches of 640, 10 epochs, adaptive KL, value clip 100, network log-std) for
P = 1 and 3. Each repeat times every configuration once after a warm-up update, the new update in this process
and then the baseline in its subprocess; the figures are medians over repeats: wall seconds per update, and
microseconds per sample and epoch. One thread each (`taskset -c 1` recommended, as REFERENCE 9 measured).

    python benchmarks/update_cost.py [--repeats 3] [--configs fast:1 fast:3 fast:11 paper:1 paper:3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

BASELINE_COMMIT = "805310c"
OBS_DIM, ACT_DIM = 14, 3
SHAPES = {"fast": dict(num_samples=2048, minibatch_size=64), "paper": dict(num_samples=100_000, minibatch_size=640)}


def batch_arrays(num_samples: int, num_members: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    members = rng.permutation(np.arange(num_samples) % num_members).astype(np.int64)
    log_std = np.full((num_samples, ACT_DIM), -0.5, np.float32)
    mean = rng.normal(size=(num_samples, ACT_DIM)).astype(np.float32) * 0.1
    actions = (mean + np.exp(log_std) * rng.normal(size=mean.shape)).astype(np.float32)
    log_probs = (-0.5 * ((actions - mean) / np.exp(log_std)) ** 2 - log_std - 0.9189385).sum(-1).astype(np.float32)
    return dict(obs=rng.normal(size=(num_samples, OBS_DIM)).astype(np.float32), actions=actions, log_probs=log_probs,
                advantages=rng.normal(size=num_samples).astype(np.float32),
                returns=rng.normal(size=num_samples).astype(np.float32), values=np.zeros(num_samples, np.float32),
                member_index=members, mean=mean, log_std=log_std)


def ppo_config_kwargs(preset: str) -> dict:
    """The two presets' update settings, in fields both versions' PPOConfig share."""
    from rap.train.config import make_config
    ppo = make_config("hopper", preset=preset).agent
    return {name: getattr(ppo, name) for name in ("epochs", "minibatch_size", "clip_coef", "vf_clip", "vf_coef",
                                                  "ent_coef", "kl_coef", "max_grad_norm", "init", "log_std_mode",
                                                  "adam_eps", "learning_rate")}


def time_updates(configs: list[tuple[str, int]], kwargs: dict[str, dict], framework: str) -> dict[str, float]:
    """Seconds of one update per configuration, after one warm-up update (compilation for the new one)."""
    from rap.train.config import PPOConfig
    from rap.train.learner import Learner
    out = {}
    for preset, members in configs:
        arrays = batch_arrays(SHAPES[preset]["num_samples"], members)
        learner = Learner(members, OBS_DIM, ACT_DIM, PPOConfig(**kwargs[preset]), seed=0)
        if framework == "torch":
            import torch
            torch.set_num_threads(1)
            batch = {k: torch.from_numpy(v) for k, v in arrays.items()}
        else:
            import jax.numpy as jnp
            from rap.ppo import PPOBatch
            batch = PPOBatch(**{k: jnp.asarray(v if k != "member_index" else v.astype(np.int32))
                                for k, v in arrays.items()})
        learner.update(batch)
        start = time.perf_counter()
        learner.update(batch)
        out[f"{preset}:{members}"] = time.perf_counter() - start
    return out


def baseline_tree() -> str | None:
    """A checkout of the previous implementation's source (or None when git cannot make one)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    folder = os.path.join(tempfile.gettempdir(), f"rap-{BASELINE_COMMIT}")
    if not os.path.isdir(os.path.join(folder, "src", "rap")):
        result = subprocess.run(["git", "-C", root, "worktree", "add", "--detach", folder, BASELINE_COMMIT],
                                capture_output=True, text=True)
        if result.returncode != 0:
            print(f"# baseline skipped: git worktree of {BASELINE_COMMIT} failed: {result.stderr.strip()}")
            return None
    return folder


def time_baseline(tree: str, configs, kwargs) -> dict[str, float] | None:
    env = {**os.environ, "PYTHONPATH": os.path.join(tree, "src")}
    code = (f"import json, sys; sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r}); "
            "from update_cost import time_updates; "
            f"print(json.dumps(time_updates({configs!r}, {kwargs!r}, 'torch')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if result.returncode != 0:
        print(f"# baseline failed: {result.stderr.strip().splitlines()[-1]}")
        return None
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--configs", nargs="+", default=["fast:1", "fast:3", "fast:11", "paper:1", "paper:3"])
    args = parser.parse_args()
    configs = [(name.split(":")[0], int(name.split(":")[1])) for name in args.configs]
    kwargs = {preset: ppo_config_kwargs(preset) for preset in SHAPES}
    import jax
    try:
        import torch  # noqa: F401
        tree = baseline_tree()
    except ImportError:
        print("# baseline skipped: torch is not installed (pip install torch==2.13.0 for the CPU build)")
        tree = None
    print(f"# update_cost: new = compiled JAX update (jax {jax.__version__}); baseline = PyTorch update of commit "
          f"{BASELINE_COMMIT}; {args.repeats} repeats (medians); {platform.machine()}, "
          f"{os.cpu_count()} cpus, affinity {sorted(os.sched_getaffinity(0))}")
    new, old = {k: [] for k in args.configs}, {k: [] for k in args.configs}
    for _ in range(args.repeats):
        for key, seconds in time_updates(configs, kwargs, "jax").items():
            new[key].append(seconds)
        baseline = time_baseline(tree, configs, kwargs) if tree else None
        for key, seconds in (baseline or {}).items():
            old[key].append(seconds)
    print(f"{'config':<10} {'N':>7} {'new s':>8} {'us/sample-epoch':>16} {'baseline s':>11} {'speedup':>8}")
    for (preset, members), key in zip(configs, args.configs):
        n, epochs = SHAPES[preset]["num_samples"], kwargs[preset]["epochs"]
        seconds = statistics.median(new[key])
        line = f"{key:<10} {n:>7} {seconds:>8.3f} {1e6 * seconds / (n * epochs):>16.2f}"
        if old[key]:
            base = statistics.median(old[key])
            line += f" {base:>11.3f} {base / seconds:>7.1f}x"
        print(line)


if __name__ == "__main__":
    main()
