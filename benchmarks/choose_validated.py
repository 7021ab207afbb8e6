"""Which rule should choose a run's delivered agent? An offline comparison on a ladder's kept validated agents.

A run trained with `--set validation_keep_agents=true` keeps every agent its validation scored
(`validated/agent_<iteration>.onnx`, docs/RUN_DIR.md). For each seed of a budget-ladder folder
(`benchmarks/budget_ladder.py`), this scores every kept agent under each rule `PxE` (the validation's P x P
sub-grid of the validation grid, E sampled episodes a cell, on the validation's own episodes:
`rap.train.validation`), chooses at each rung of the ladder the best agent within that budget (the earlier of a
tie, as training does; a rule `PxE+M` keeps an agent until a later one beats it by more than M), and evaluates
each chosen agent as the ladder evaluates (nominal, grid and holdouts, 10 sampled episodes a setting at seed 0,
and the deterministic nominal). The run's own rule takes the run's own
scores (metrics.csv's) and must choose the ladder's own rung agents, file for file: the script checks it. Since
the validation draws from no generator of the training, every rule sees the same trajectory of agents, so the
rules' figures pair seed by seed.

    python benchmarks/choose_validated.py results/budget-ladder/ppo-kept [--rules 4x3 11x1 4x8 4x3+50] [--seeds 0 1]
                                          [--threads 1] [--episodes 10]

Prints, per rule and rung, the mean over seeds of each measure and where the chosen agents come from, then each
rule's paired change from the lowest rung and its paired difference from the first rule; the mean whole-grid
score of the kept agents by env steps (how the run's own agents move with budget) comes first. Scores and test
figures are cached per seed (`seed<k>/validated_scores.json`, `seed<k>/validated_tests.json`), so two processes
can share a folder's seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np

from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase
from rap.eval.targets import EvalTarget, target_from_onnx
from rap.train.run import VALIDATED_DIR, read_config, read_metrics
from rap.train.validation import validation_cells, validation_seed
from rap.util.files import atomic_write_text

from budget_ladder import MEASURES, measure, paired_change  # the ladders' evaluation, beside this script

def parse_rule(text: str) -> tuple[int, int, float]:
    """'4x3' -> (points per axis, episodes per cell, margin 0); '4x3+50': a later agent replaces the kept one
    only when it scores more than 50 above it."""
    match = re.fullmatch(r"(\d+)x(\d+)(?:\+(\d+(?:\.\d*)?))?", text)
    if not match:
        raise SystemExit(f"a rule is POINTSxEPISODES[+MARGIN], for example 4x3 or 4x3+50; got {text!r}")
    return int(match.group(1)), int(match.group(2)), float(match.group(3) or 0)


def scored_rule(text: str) -> str:
    """The rule whose scores `text` chooses by: '4x3+50' -> '4x3'."""
    return text.split("+")[0]


def cached(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def kept_agents(run_dir: Path) -> dict[int, Path]:
    """{iteration: its kept agent file} of a run trained with validation_keep_agents."""
    return {int(path.stem.split("_")[1]): path for path in sorted((run_dir / VALIDATED_DIR).glob("agent_*.onnx"))}


def own_rule(config) -> str:
    return f"{config.validation_points}x{config.validation_episodes}"


def run_target(path: Path, config) -> EvalTarget:
    """A kept agent as `rap eval` takes its run: the run's actuator clamp (a lone file's default is the clamp)."""
    return dataclasses.replace(target_from_onnx(path, config.robot),
                               clamp_perturbed_action=config.clamp_perturbed_action)


def score_agents(seed_dir: Path, rules: list[str], threads: int) -> dict[str, dict[str, float]]:
    """{file name: {rule: the agent's mean return on the rule's validation episodes}} of a seed's kept agents.

    The run's own rule's scores are the run's own (metrics.csv's `validation_return`): a Hopper episode is
    chaotic, so onnxruntime's rounding, which is not XLA's, gives another draw of the same rule (a relative
    change of 1e-7 in the actions moves a trained agent's 48-episode mean by about 80)."""
    run_dir = seed_dir / "run"
    config = read_config(run_dir)
    own = {int(row["iteration"]): float(row["validation_return"]) for row in read_metrics(run_dir)
           if not math.isnan(row.get("validation_return", math.nan))}
    cache_path = seed_dir / "validated_scores.json"
    scores = cached(cache_path)
    for iteration, path in kept_agents(run_dir).items():
        row = scores.setdefault(path.name, {})
        for rule in rules:
            if rule == own_rule(config):
                row[rule] = own[iteration]
            if rule in row:
                continue
            points, episodes, _ = parse_rule(rule)
            rule_config = dataclasses.replace(config, validation_points=points, validation_episodes=episodes)
            cases = [SuiteCase(cell) for cell in validation_cells(rule_config)]
            table = evaluate_cases(run_target(path, config), cases, episodes,
                                   seed=validation_seed(rule_config), num_threads=threads, progress=False)
            row[rule] = float(table["return"].mean())
        atomic_write_text(cache_path, json.dumps(scores, indent=1))
    return scores


def test_agent(seed_dir: Path, name: str, episodes: int, threads: int) -> dict[str, float]:
    """The ladder's measures of one kept agent (benchmarks/budget_ladder.py's `evaluate`), cached."""
    cache_path = seed_dir / "validated_tests.json"
    tests = cached(cache_path)
    if name not in tests:
        config = read_config(seed_dir / "run")
        tests[name] = measure(run_target(seed_dir / "run" / VALIDATED_DIR / name, config), episodes, threads)
        atomic_write_text(cache_path, json.dumps(tests, indent=1))
    return tests[name]


def choose(scores: dict[str, dict[str, float]], iterations: dict[int, Path], rule: str, last_iteration: int) -> str:
    """The file name of the kept agent up to `last_iteration` that `rule` delivers: the best-scoring (the earlier
    of a tie), or with a margin the last that beat the one kept before it by more than the margin."""
    margin, scored = parse_rule(rule)[2], scored_rule(rule)
    best_name, best_score = None, -math.inf
    for iteration in sorted(iterations):
        name = iterations[iteration].name
        if iteration <= last_iteration and scores[name][scored] > best_score + (margin if best_name else 0):
            best_name, best_score = name, scores[name][scored]
    return best_name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path, help="a ladder folder whose runs kept their validated agents")
    parser.add_argument("--rules", nargs="+", default=["4x3", "11x1", "4x8"],
                        help="POINTSxEPISODES[+MARGIN]; the first is the baseline of the paired differences")
    parser.add_argument("--seeds", nargs="+", type=int, help="only these seeds (default: every seed of the folder)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--episodes", type=int, default=10, help="test episodes per setting (the ladders' 10)")
    args = parser.parse_args()
    for rule in args.rules:
        parse_rule(rule)
    seed_dirs = {int(p.name[4:]): p for p in sorted(args.folder.glob("seed*"))
                 if p.name[4:].isdigit() and (p / "run" / VALIDATED_DIR).is_dir()}
    if args.seeds is not None:
        seed_dirs = {seed: path for seed, path in seed_dirs.items() if seed in args.seeds}
    if not seed_dirs:
        raise SystemExit(f"{args.folder} has no seed<k>/run/{VALIDATED_DIR}/: train its ladder with "
                         "--set validation_keep_agents=true")
    whole = "11x1"  # the whole grid, one episode a cell: the robustness curve of the kept agents
    rules = list(dict.fromkeys([*map(scored_rule, args.rules), whole]))  # the scores the rules need
    chosen: dict[str, dict[int, dict[int, dict]]] = {rule: {} for rule in args.rules}  # rule -> budget -> seed
    curve: dict[int, list[float]] = {}
    for seed, seed_dir in seed_dirs.items():
        print(f"seed {seed}: scoring {len(kept_agents(seed_dir / 'run'))} kept agents", flush=True)
        scores = score_agents(seed_dir, rules, args.threads)
        config = read_config(seed_dir / "run")
        iterations = kept_agents(seed_dir / "run")
        iteration_of = {path.name: iteration for iteration, path in iterations.items()}
        for iteration, path in iterations.items():
            curve.setdefault(round(iteration * config.samples_per_iteration / 1e6), []).append(scores[path.name][whole])
        ladder = cached(seed_dir / "ladder.json")
        for budget in sorted(map(int, ladder)):
            last = dataclasses.replace(config, total_steps=budget).num_iterations
            for rule in args.rules:
                name = choose(scores, iterations, rule, last)
                chosen[rule].setdefault(budget, {})[seed] = {"iteration": iteration_of[name],
                                                             **test_agent(seed_dir, name, args.episodes,
                                                                          args.threads)}
                if rule == own_rule(config):  # the run's own choice, from its own scores: the ladder's rung agent
                    rung = (seed_dir / f"agent_{budget}.onnx").read_bytes()
                    if rung != (seed_dir / "run" / VALIDATED_DIR / name).read_bytes():
                        raise SystemExit(f"seed {seed} at {budget:,}: the run's own rule chose {name}, which is not "
                                         f"the ladder's agent_{budget}.onnx")
                    tested = chosen[rule][budget][seed]
                    if any(not math.isclose(tested[m], ladder[str(budget)][m], rel_tol=1e-6) for m in MEASURES):
                        print(f"  seed {seed} at {budget:,}: the rung agent tests otherwise than in ladder.json "
                              f"({', '.join(f'{m} {tested[m]:.0f}/{ladder[str(budget)][m]:.0f}' for m in MEASURES)})")
    print("kept agents' mean whole-grid score (11x1) by env steps, millions rounded: " + ", ".join(
        f"{m}M {np.mean(v):.0f} ({len(v)})" for m, v in sorted(curve.items())))
    budgets = sorted(chosen[args.rules[0]])
    for rule in args.rules:
        for budget in budgets:
            seeds = sorted(chosen[rule][budget])
            rows = [chosen[rule][budget][s] for s in seeds]
            means = " / ".join(f"{np.mean([r[m] for r in rows]):.0f}" for m in MEASURES)
            steps = ", ".join(str(r["iteration"]) for r in rows)
            print(f"{rule:>6} {budget:>10,} (seeds {seeds}): nominal / grid / holdouts / deterministic {means}; "
                  f"chosen iterations {steps}")
        low, high = budgets[0], budgets[-1]
        seeds = sorted(chosen[rule][high])
        for name in MEASURES:
            mean, se = paired_change([chosen[rule][high][s][name] for s in seeds],
                                     [chosen[rule][low][s][name] for s in seeds])
            line = f"{'':>8}{name} {low:,} -> {high:,}: {mean:+.0f} (se {se:.0f})"
            if rule != args.rules[0]:
                mean, se = paired_change([chosen[rule][high][s][name] for s in seeds],
                                         [chosen[args.rules[0]][high][s][name] for s in seeds])
                line += f"; at {high:,} against {args.rules[0]} {mean:+.0f} (se {se:.0f})"
            print(line)


if __name__ == "__main__":
    main()
