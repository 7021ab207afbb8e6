"""The functions behind `rap eval` and `rap swap`: check everything, then run, then write (issue 4).

All input is checked (run directory, policy sizes, suite names, episode counts, sampling outputs) before the
first episode runs and before any file or folder is created, so bad input leaves nothing behind.
"""

from __future__ import annotations

import os

from rap.eval.runner import plan_suite, run_plan
from rap.eval.suites import SuiteOptions, suites_for
from rap.eval.swap import swap_matrix, write_swap_result
from rap.eval.tables import write_suite_result
from rap.eval.targets import load_run, target_from_onnx
from rap.util.errors import UserError
from rap.util.files import check_output_dir
from rap.util.names import UPRIGHT_MAJORITY, UPRIGHT_SHARE
from rap.util.text import action_mode, counted

__all__ = ["eval_command", "swap_command"]


def eval_command(run_dir: str | None, *, suite: str, policy: str | None = None, robot: str | None = None,
                 out: str | None = None, episodes: int | None = None, stochastic: bool = True,
                 friction_range: str | None = None, seed: int = 0, num_threads: int | None = None,
                 attack_steps: int = SuiteOptions.attack_steps, attack_seeds: int = SuiteOptions.attack_seeds,
                 attack_adversary: str = SuiteOptions.attack_adversary, uncertainty_set: str | None = None,
                 points: int | None = None, sample: int | None = None,
                 threshold: float | None = None, noise_scales: tuple[float, ...] | None = None,
                 noise_start: int = 0, noise_every: int = 1, policy_output: str | None = None,
                 progress: bool = True) -> list[str]:
    """Evaluate a run directory (results in RUN_DIR/eval unless `out`) or a lone ONNX policy on `robot`
    (results in `out`; `policy_output` names its action among several outputs); returns one summary line per
    suite, each saying how actions were chosen."""
    if (run_dir is None) == (policy is None):
        raise UserError("give a run directory (rap eval DIR) or a policy file (rap eval --policy FILE.onnx "
                        "--env ROBOT --out OUTDIR), not both and not neither")
    if policy is not None:
        if robot is None or out is None:
            raise UserError("--policy needs --env ROBOT (the robot it acts on) and --out OUTDIR (where results go)")
        target = target_from_onnx(policy, robot, action_output=policy_output)
    else:
        if policy_output is not None:
            raise UserError("--policy-output names the action of a --policy file; a run's agent.onnx has its "
                            "'action' output")
        if robot is not None:
            raise UserError("--env is for --policy only; a run directory names its robot in policy.json")
        target = load_run(run_dir)
        out = out if out is not None else os.path.join(run_dir, "eval")
    check_output_dir(out)
    if suite != "uncertainty" and any(v is not None for v in (uncertainty_set, points, sample, threshold)):
        raise UserError("--set, --points, --sample and --threshold go with --suite uncertainty")
    if points is not None and sample is not None:
        raise UserError("give --points K (a grid of K per axis) or --sample N (N random points), not both")
    if suite != "noise" and (noise_scales is not None or noise_start != 0 or noise_every != 1):
        raise UserError("--noise-scales, --noise-start and --noise-every go with --suite noise")
    if suite != "attack" and attack_adversary != SuiteOptions.attack_adversary:
        raise UserError("--attack-adversary goes with --suite attack")
    options = SuiteOptions(episodes=episodes, friction_range=friction_range, stochastic=stochastic, seed=seed,
                           attack_steps=attack_steps, attack_seeds=attack_seeds, attack_adversary=attack_adversary,
                           physics_threads=num_threads,
                           uncertainty_set=uncertainty_set, points=points, sample=sample, threshold=threshold,
                           noise_scales=noise_scales, noise_start=noise_start, noise_every=noise_every,
                           progress=progress)
    plans = [plan_suite(target, s, options) for s in suites_for(suite, target)]
    lines = []
    for plan in plans:
        result = run_plan(plan, num_threads=num_threads, progress=progress)
        paths = write_suite_result(result, out)
        cases = result.per_case()
        worst = cases.loc[cases["mean"].idxmin()]
        worst_name = worst["setting"] + (f" adversary {worst['adversary']}" if worst["adversary"] else "")
        lines.append(f"{plan.suite.name} ({options.action_mode}): {counted(len(result.episodes), 'episode')} over "
                     f"{counted(len(cases), 'setting')}, mean return "
                     f"{result.episodes['return'].mean():.1f}, worst setting {worst_name} {worst['mean']:.1f} -> "
                     f"{', '.join(paths)}")
        if plan.suite.records_upright:
            shares = result.episodes[UPRIGHT_SHARE]
            upright = int((shares > UPRIGHT_MAJORITY).sum())
            lines.append(f"posture: {upright} of {counted(len(shares), 'episode')} upright (the torso up for more "
                         f"than half its steps); mean upright share {shares.mean():.2f}")
        if plan.suite.summarize is not None and "set_summary" in (extra := plan.suite.summarize(result)):
            summary = extra["set_summary"]
            above = (f", {summary['fraction_at_or_above_threshold']:.0%} of points at or above {summary['threshold']:g}"
                     if summary["threshold"] is not None else "")
            lines.append(f"set {extra['uncertainty_set']['name']}: {counted(summary['points'], 'point')}, mean over "
                         "points "
                         f"{summary['mean_over_points']:.1f}, worst point {summary['worst_point_setting']} "
                         f"{summary['worst_point_mean']:.1f}{above}")
    return lines


def swap_command(run_dirs: list[str], *, out: str, episodes: int | None = None, stochastic: bool = True,
                 seed: int = 0, num_threads: int | None = None, progress: bool = True) -> list[str]:
    """The swap matrix of `run_dirs` written to `out`; returns summary lines (saying how actions were chosen)."""
    check_output_dir(out)
    result = swap_matrix(list(run_dirs), episodes=episodes, stochastic=stochastic, seed=seed,
                         num_threads=num_threads, progress=progress)
    paths = write_swap_result(result, out)
    matrix = result.matrix.to_numpy()
    diagonal = matrix.diagonal().mean()
    lines = [f"swap ({action_mode(stochastic)}): {counted(len(matrix), 'run')}, diagonal mean {diagonal:.1f}"]
    if len(matrix) > 1:
        off_diagonal = (matrix.sum() - matrix.trace()) / (matrix.size - len(matrix))
        lines[0] += f", off-diagonal mean {off_diagonal:.1f}"
    lines.append(f"-> {', '.join(paths)}")
    return lines
