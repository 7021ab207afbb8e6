"""Experiments: studies of many runs, run locally or on Ray, then reported (issue 5).

    from rap.experiments import load_study, run_study
    study = load_study("hopper-main", seeds="0-4", total_steps=2_000_000)
    run_study(study, "results/hopper-main")                        # one run after another, in this process
    run_study(study, "results/hopper-main", workers=2)             # two at a time, in worker processes
    run_study(study, "results/hopper-main", backend="ray", address="127.0.0.1:6379")

The study directory:

    study.json                           the resolved study; a different study into the same DIR is refused
    runs/<environment>/<method>/seed<k>/ one run directory each (docs/RUN_DIR.md), with eval/<suite>.csv|json
    hparams/<environment>/<method>/lambda<l>_lr<r>/seed0/   selection trials (--select-hparams)
    hparams/selection.csv                every trial's mean validation-grid return; `selected` marks the choice
    swap/<environment>/<method>/         swap.csv, swap_long.csv, swap.png, README.md, runs.json (rap swap)
    report.md, figures/*.png, tables/*.csv   the report (rap.report; `rap report DIR` redraws it)

`<method>` is ppo, adversary, rap<N> or dr; `<environment>` a robot, or robot-range (halfcheetah-good).
"""

from rap.experiments.backends import BACKENDS, Backend, Job, LocalBackend, RayBackend, make_backend
from rap.experiments.runs import SwapSpec, run_one, run_swap
from rap.experiments.spec import (HPARAM_GRIDS, STUDIES, RunSpec, StudySpec, load_study, parse_environment,
                                  parse_method, parse_seeds, plan_hparam_trials, plan_runs)
from rap.experiments.study import StudyFailed, StudyOutcome, run_study, select_hparams

__all__ = [
    "BACKENDS",
    "HPARAM_GRIDS",
    "STUDIES",
    "Backend",
    "Job",
    "LocalBackend",
    "RayBackend",
    "RunSpec",
    "StudyFailed",
    "StudyOutcome",
    "StudySpec",
    "SwapSpec",
    "load_study",
    "make_backend",
    "parse_environment",
    "parse_method",
    "parse_seeds",
    "plan_hparam_trials",
    "plan_runs",
    "run_one",
    "run_study",
    "run_swap",
    "select_hparams",
]
