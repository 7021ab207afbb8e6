"""Networks stacked over a population axis (JAX): MLPs, Gaussian policies, values; running normalisers (numpy)."""

import os

import jax

# A rollout step is a compiled call of ~100 us of work; JAX's asynchronous CPU dispatch hands each call to another
# thread and back, which cost more than the work itself (a step 1.3-1.8x slower, benchmarks/act_step.py). Run
# compiled calls on the calling thread; they still release the GIL, so two learners' updates run at once.
jax.config.update("jax_cpu_enable_async_dispatch", False)


def _enable_compilation_cache() -> None:
    """Keep compiled functions on disk between runs: a run compiles its rollout step, GAE and two updates (about
    10 s on a laptop core), and the next run with the same shapes loads them instead (about 1 s). The folder is
    `$RAP_JAX_CACHE_DIR`, else `$XDG_CACHE_HOME/rap/jax` or `~/.cache/rap/jax`; `RAP_JAX_CACHE_DIR=off` turns it
    off. A cache folder the user configured for JAX itself (`JAX_COMPILATION_CACHE_DIR`) is left alone."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
        return
    folder = os.environ.get("RAP_JAX_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rap", "jax")
    if folder.lower() in ("off", "0", "none", ""):
        return
    jax.config.update("jax_compilation_cache_dir", folder)
    # the defaults skip entries that compile in under a second: most of ours, which still add up per run
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


_enable_compilation_cache()

from rap.nets.distributions import gaussian_entropy, gaussian_kl, gaussian_log_prob  # noqa: E402
from rap.nets.normalization import RunningMeanStd  # noqa: E402
from rap.nets.policies import (  # noqa: E402
    PolicySpec, init_population_policy, init_population_value, member_distribution, member_value,
    population_distribution, population_values)
from rap.nets.population_mlp import init_population_mlp, mlp_forward  # noqa: E402

__all__ = [
    "PolicySpec",
    "RunningMeanStd",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_log_prob",
    "init_population_mlp",
    "init_population_policy",
    "init_population_value",
    "member_distribution",
    "member_value",
    "mlp_forward",
    "population_distribution",
    "population_values",
]
