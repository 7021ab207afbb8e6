"""The one evaluation path of the research tool: the studies' measures of an agent, and its action std.

Every subcommand that scores an agent (`ladder`, `draws`, `choose`) scores it here, so that their figures pair:
the same suites, the same episodes, the same evaluation seed give the same numbers (`draws` checks its
evaluation seed 0 against the ladder's own figures).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import onnxruntime as ort

from rap.eval import EvalTarget, SuiteOptions, run_suite, target_from_onnx

from rap_research.measures import EVAL_SEED, LADDER_EPISODES, MEASURES, check_measures

__all__ = ["EVAL_SEED", "LADDER_EPISODES", "MEASURES", "StdProbe", "agent_std", "check_measures", "measure",
           "paired_change", "run_target"]


def measure(target: EvalTarget, episodes: int, num_threads: int | None = None, *, seed: int = EVAL_SEED,
            measures: tuple[str, ...] = MEASURES) -> dict[str, float]:
    """{measure: the agent's mean return over the measure's settings (each the mean of `episodes` episodes)}."""
    out = {}
    for key in measures:
        suite, stochastic = ("nominal", False) if key == "nominal_deterministic" else (key, True)
        table = run_suite(target, suite, SuiteOptions(episodes=episodes, seed=seed, stochastic=stochastic),
                          num_threads=num_threads, progress=False).episodes
        out[key] = float(table.groupby("setting")["return"].mean().mean())
    return out


def run_target(path: Path, config) -> EvalTarget:
    """A lone agent file of a run (a ladder's `agent_<budget>.onnx`, a kept validated agent) as `rap eval` takes
    its run: with the run's actuator clamp, where a lone file's default is the clamp (docs/RUN_DIR.md)."""
    return dataclasses.replace(target_from_onnx(path, config.robot),
                               clamp_perturbed_action=config.clamp_perturbed_action)


class StdProbe:
    """An `ActionSource` (rap.eval.policy) that acts as the ONNX policy it wraps and keeps every observation
    `[B, obs_dim]` it is asked to act on, so that the policy's std can be read on the states it visited."""

    force_adversary = None

    def __init__(self, inner):
        self.inner, self.observations = inner, []
        self.name, self.obs_dim, self.action_dim, self.can_sample = (inner.name, inner.obs_dim, inner.action_dim,
                                                                     inner.can_sample)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        self.observations.append(np.array(obs, dtype=np.float32))
        return self.inner.act(obs, noise)


def agent_std(target: EvalTarget, episodes: int, num_threads: int | None = None, *, seed: int = EVAL_SEED) -> float:
    """The std the target's agent file samples its actions with: exp of its `log_std` output (the std floor
    included, `rap.nets.export`), averaged over the action dimensions and over the states of its sampled
    nominal episodes (`episodes` of them, at evaluation seed `seed`).

    A `fast`-preset agent's std is one learned vector, the same at every state, so this is that vector's mean;
    an agent whose network outputs its std (`log_std_mode = network`, the paper's) is read where it acts. This
    is the figure metrics.csv's `agent_std` gives for the policy that ran an iteration's rollout; for the
    delivered agent (policy.json's `selection`) no row of metrics.csv holds it when it is the last iterate."""
    probe = StdProbe(target.agent)
    run_suite(dataclasses.replace(target, agent=probe), "nominal", SuiteOptions(episodes=episodes, seed=seed),
              num_threads=num_threads, progress=False)
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1  # as rap.eval.policy opens its sessions
    session = ort.InferenceSession(target.agent.path, sess_options=options, providers=["CPUExecutionProvider"])
    (log_std,) = session.run(["log_std"], {session.get_inputs()[0].name: np.concatenate(probe.observations)})
    return float(np.exp(log_std.astype(np.float64)).mean())


def paired_change(after: list[float], before: list[float]) -> tuple[float, float]:
    """Mean and standard error of `after - before`, seed by seed (the same seeds in the same order, >= 2)."""
    changes = np.asarray(after, dtype=np.float64) - np.asarray(before, dtype=np.float64)
    return float(changes.mean()), float(changes.std(ddof=1) / np.sqrt(len(changes)))
