"""Robustness evaluation (issue 4): suites of dynamics settings (and adversaries) run batched, tidy tables.

    target = load_run("runs/hopper_rap3")               # or target_from_onnx("policy.onnx", "hopper")
    result = run_suite(target, "grid", SuiteOptions(episodes=20, seed=0))
    write_suite_result(result, "runs/hopper_rap3/eval")  # grid.csv, grid.json, grid.png

A new suite: `register_suite(Suite(name, description, build_cases))`, where `build_cases(target, options)`
returns a list of `SuiteCase(setting, adversary, adversary_label)`; `run_suite` and `rap eval --suite name`
then run it batched like the built-in ones.
"""

from rap.eval import attack as _attack  # noqa: F401  (registers the attack suite)
from rap.eval import noise as _noise  # noqa: F401  (registers the noise suite)
from rap.eval import uncertainty as _uncertainty  # noqa: F401  (registers the uncertainty suite)
from rap.eval.policy import ActionSource, OnnxPolicy, observe_previous_action_for
from rap.eval.runner import RESULT_COLUMNS, SuitePlan, SuiteResult, evaluate_cases, plan_suite, run_plan, run_suite
from rap.eval.suites import SUITES, Suite, SuiteCase, SuiteOptions, get_suite, register_suite, suites_for
from rap.eval.swap import SwapResult, swap_matrix, write_swap_result
from rap.eval.tables import suite_summary, write_suite_result
from rap.eval.targets import EvalTarget, load_run, target_from_onnx

__all__ = [
    "RESULT_COLUMNS",
    "SUITES",
    "ActionSource",
    "EvalTarget",
    "OnnxPolicy",
    "Suite",
    "SuiteCase",
    "SuiteOptions",
    "SuitePlan",
    "SuiteResult",
    "SwapResult",
    "evaluate_cases",
    "get_suite",
    "load_run",
    "observe_previous_action_for",
    "plan_suite",
    "register_suite",
    "run_plan",
    "run_suite",
    "suite_summary",
    "suites_for",
    "swap_matrix",
    "target_from_onnx",
    "write_suite_result",
    "write_swap_result",
]
