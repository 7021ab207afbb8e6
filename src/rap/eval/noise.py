"""The `noise` suite: evaluation-only noise on what the agent observes and on what it commands (issue 13).

Robust-Gymnasium (Gu et al. 2024) stresses policies with observation and action noise rather than model
changes; this suite does the same on the nominal robot. A `NoiseSpec` adds, per dimension and independently,
Gaussian noise (std `scale`) or uniform noise (on [-scale, scale]) to

- `observation`: the environment's observation as the agent sees it (the appended previous action is the
  simulator's own record and stays exact), or
- `action`: the agent's action before the simulator clips it to the action bound (the perturbed action then
  appears as the previous action, as an adversary's does),

on the steps of a schedule: from episode step `start`, every `every`-th step. The suite's cases are the
nominal robot without noise, then every (target, distribution, scale) of `--noise-scales` (default 0.01,
0.05, 0.1, 0.2). The noise is drawn from its own stream of the evaluation seed, batched over all envs, so a
result is reproducible from `--seed`.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from rap.envs.dynamics import DynamicsSetting
from rap.eval.noise_spec import DEFAULT_NOISE_SCALES, NOISE_DISTRIBUTIONS, NOISE_TARGETS, NoiseSpec
from rap.eval.suites import Suite, SuiteCase, SuiteOptions, register_suite
from rap.eval.targets import EvalTarget
from rap.util.errors import UserError

__all__ = ["DEFAULT_NOISE_SCALES", "NOISE_DISTRIBUTIONS", "NOISE_TARGETS", "NoiseSpec"]


def noise_specs(options: SuiteOptions) -> list[NoiseSpec]:
    scales = DEFAULT_NOISE_SCALES if options.noise_scales is None else tuple(options.noise_scales)
    if not scales:
        raise UserError("the noise suite needs at least one scale (--noise-scales 0.05,0.1)")
    return [NoiseSpec(target, distribution, float(scale), options.noise_start, options.noise_every)
            for target in NOISE_TARGETS for distribution in NOISE_DISTRIBUTIONS for scale in scales]


def _cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    cases = [SuiteCase(DynamicsSetting())]
    cases += [SuiteCase(DynamicsSetting(name=spec.label), noise=spec) for spec in noise_specs(options)]
    return cases


def _summary(result) -> dict:
    specs = [None] + noise_specs(result.plan.options)
    return {"noise": [None if spec is None else {"setting": spec.label, "target": spec.target,
                                                 "distribution": spec.distribution, "scale": spec.scale,
                                                 "start": spec.start, "every": spec.every} for spec in specs]}


def _figure(result) -> Figure:
    """Mean return against the noise scale, one line per (target, distribution), the noiseless return dashed."""
    cases = result.per_case()
    specs = noise_specs(result.plan.options)
    means = dict(zip(cases["setting"], cases["mean"]))
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for target in NOISE_TARGETS:
        for distribution, style in zip(NOISE_DISTRIBUTIONS, ("-o", "--s")):
            chosen = [s for s in specs if s.target == target and s.distribution == distribution]
            ax.plot([s.scale for s in chosen], [means[s.label] for s in chosen], style,
                    label=f"{target}, {distribution}")
    ax.axhline(means["nominal"], color="grey", linestyle=":", label="no noise")
    ax.set_xlabel("noise scale (Gaussian std, uniform half-width), per dimension")
    ax.set_ylabel("mean return")
    plan = result.plan
    ax.set_title(f"{plan.target.label} on {plan.target.robot.name}: observation and action noise\n"
                 f"({plan.options.figure_note})",
                 fontsize=10)
    ax.legend(fontsize=8)
    return fig


register_suite(Suite("noise", "observation and action noise on the nominal robot (--noise-scales)", _cases,
                     in_all=False, draw=_figure, summarize=_summary))
