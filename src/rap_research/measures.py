"""The measures a ladder takes of an agent, by name: light, so that `--help` needs no simulator or JAX."""

from __future__ import annotations

from rap.util.errors import UserError

__all__ = ["EVAL_SEED", "LADDER_EPISODES", "MEASURES", "check_measures"]

EVAL_SEED = 0  # the studies' eval_seed: every configuration meets the same initial states and action noise
LADDER_EPISODES = 10  # sampled episodes per setting of a ladder's evaluation (the studies use 20)
# the studies' three measures with sampled actions (REFERENCE 5: "stochastic rollouts"), each the mean over its
# settings, and the nominal return with deterministic actions beside them
MEASURES = ("nominal", "grid", "holdout", "nominal_deterministic")


def check_measures(measures) -> tuple[str, ...]:
    """`measures` as a tuple in MEASURES' order; a UserError naming any unknown one."""
    unknown = [name for name in measures if name not in MEASURES]
    if unknown or not measures:
        raise UserError(f"unknown measure {', '.join(map(repr, unknown)) or '(none given)'}; choose among "
                        f"{', '.join(MEASURES)}")
    return tuple(name for name in MEASURES if name in measures)
