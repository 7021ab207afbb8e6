"""Which rule should choose a run's delivered agent? An offline comparison on a ladder's kept validated agents.

A run trained with `--set validation_keep_agents=true` keeps every agent its validation scored
(`validated/agent_<iteration>.onnx`, docs/RUN_DIR.md). For each seed of such a ladder, `choose` scores every
kept agent under each rule `PxE` (the validation's P x P sub-grid of the validation grid, E sampled episodes a
cell, on the validation's own episodes: `rap.train.validation`), chooses at each rung of the ladder the best
agent within that budget (the earlier of a tie, as training does; a rule `PxE+M` keeps an agent until a later
one beats it by more than M), and tests each chosen agent as the ladder does (`rap_research.evaluate.measure`).
The run's own rule takes the run's own scores (metrics.csv's) and must choose the ladder's own rung agents,
file for file: that is checked. Since the validation draws from no generator of the training, every rule sees
the same trajectory of agents, so the rules' figures pair seed by seed.

Scores and test figures are cached per seed (`rap_research.cache.SCORES` and `TESTS`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase
from rap.train.run import VALIDATED_DIR, read_config, read_metrics
from rap.train.validation import validation_cells, validation_seed
from rap.util.errors import UserError

from rap_research.cache import LADDER, SCORES, TESTS
from rap_research.evaluate import LADDER_EPISODES, MEASURES, measure, paired_change, run_target

__all__ = ["choose_validated", "parse_rule"]

WHOLE_GRID = "11x1"  # the whole grid, one episode a cell: the robustness curve of the kept agents


def parse_rule(text: str) -> tuple[int, int, float]:
    """'4x3' -> (points per axis, episodes per cell, margin 0); '4x3+50': a later agent replaces the kept one
    only when it scores more than 50 above it."""
    match = re.fullmatch(r"(\d+)x(\d+)(?:\+(\d+(?:\.\d*)?))?", text.strip())
    if not match or int(match.group(1)) < 2 or int(match.group(2)) < 1:
        raise UserError(f"a rule is POINTSxEPISODES[+MARGIN] with 2 points or more and 1 episode or more, for "
                        f"example 4x3 or 4x3+50; got {text!r}")
    return int(match.group(1)), int(match.group(2)), float(match.group(3) or 0)


def scored_rule(text: str) -> str:
    """The rule whose scores `text` chooses by: '4x3+50' -> '4x3'."""
    return text.split("+")[0]


def kept_agents(run_dir: Path) -> dict[int, Path]:
    """{iteration: its kept agent file} of a run trained with validation_keep_agents."""
    return {int(path.stem.split("_")[1]): path for path in sorted((run_dir / VALIDATED_DIR).glob("agent_*.onnx"))}


def own_rule(config) -> str:
    return f"{config.validation_points}x{config.validation_episodes}"


def score_agents(seed_dir: Path, rules: list[str], threads: int) -> dict[str, dict[str, float]]:
    """{file name: {rule: the agent's mean return on the rule's validation episodes}} of a seed's kept agents.

    The run's own rule's scores are the run's own (metrics.csv's `validation_return`): a Hopper episode is
    chaotic, so onnxruntime's rounding, which is not XLA's, gives another draw of the same rule (a relative
    change of 1e-7 in the actions moves a trained agent's 48-episode mean by about 80: `nudge`)."""
    run_dir = seed_dir / "run"
    config = read_config(run_dir)
    own = {int(row["iteration"]): float(row["validation_return"]) for row in read_metrics(run_dir)
           if not math.isnan(row.get("validation_return", math.nan))}
    scores = SCORES.read(seed_dir)
    for iteration, path in kept_agents(run_dir).items():
        row = scores.setdefault(path.name, {})
        before = dict(row)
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
        if row != before:  # each agent's scores as soon as they are known: a stopped command keeps them
            SCORES.write(seed_dir, scores)
    return scores


def agent_tests(seed_dir: Path, name: str, episodes: int, threads: int) -> dict[str, float]:
    """The ladder's measures of one kept agent, cached (under its file name for the ladders' episodes, with the
    episodes appended for another count)."""
    key = name if episodes == LADDER_EPISODES else f"{name}-{episodes}ep"
    tests = TESTS.read(seed_dir)
    if key not in tests:
        config = read_config(seed_dir / "run")
        tests[key] = measure(run_target(seed_dir / "run" / VALIDATED_DIR / name, config), episodes, threads)
        TESTS.write(seed_dir, tests)
    return tests[key]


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


def choose_validated(folder: Path, rules: list[str], seeds: tuple[int, ...] | None, threads: int, episodes: int,
                     log: Callable[[str], None]) -> None:
    """Score, choose and test under every rule (the first is the baseline of the paired differences), and print
    per rule and rung the means over seeds and where the chosen agents come from, then the paired changes."""
    for rule in rules:
        parse_rule(rule)
    seed_dirs = {int(p.name[4:]): p for p in sorted(Path(folder).glob("seed*"))
                 if p.name[4:].isdigit() and (p / "run" / VALIDATED_DIR).is_dir()}
    if seeds is not None:
        seed_dirs = {seed: path for seed, path in seed_dirs.items() if seed in seeds}
    if not seed_dirs:
        raise UserError(f"{folder} has no seed<k>/run/{VALIDATED_DIR}/ (of the seeds asked for): train its ladder "
                        "with --set validation_keep_agents=true")
    needed = list(dict.fromkeys([*map(scored_rule, rules), WHOLE_GRID]))  # the scores the rules need
    chosen: dict[str, dict[int, dict[int, dict]]] = {rule: {} for rule in rules}  # rule -> budget -> seed
    curve: dict[int, list[float]] = {}
    for seed, seed_dir in seed_dirs.items():
        iterations = kept_agents(seed_dir / "run")
        log(f"seed {seed}: scoring {len(iterations)} kept agents")
        scores = score_agents(seed_dir, needed, threads)
        config = read_config(seed_dir / "run")
        iteration_of = {path.name: iteration for iteration, path in iterations.items()}
        for iteration, path in iterations.items():
            curve.setdefault(round(iteration * config.samples_per_iteration / 1e6), []).append(
                scores[path.name][WHOLE_GRID])
        ladder = LADDER.read(seed_dir)
        for budget in sorted(map(int, ladder)):
            last = dataclasses.replace(config, total_steps=budget).num_iterations
            for rule in rules:
                name = choose(scores, iterations, rule, last)
                tested = {"iteration": iteration_of[name], **agent_tests(seed_dir, name, episodes, threads)}
                chosen[rule].setdefault(budget, {})[seed] = tested
                if rule != own_rule(config):
                    continue
                # the run's own choice, from its own scores, must be the ladder's rung agent
                if (seed_dir / f"agent_{budget}.onnx").read_bytes() != (seed_dir / "run" / VALIDATED_DIR / name).read_bytes():
                    raise UserError(f"seed {seed} at {budget:,}: the run's own rule chose {name}, which is not the "
                                    f"ladder's agent_{budget}.onnx")
                if any(not math.isclose(tested[m], ladder[str(budget)][m], rel_tol=1e-6) for m in MEASURES
                       if m in ladder[str(budget)]):
                    log(f"  seed {seed} at {budget:,}: the rung agent tests otherwise than in ladder.json ("
                        + ", ".join(f"{m} {tested[m]:.0f}/{ladder[str(budget)][m]:.0f}" for m in MEASURES
                                    if m in ladder[str(budget)]) + ")")
    log("kept agents' mean whole-grid score (11x1) by env steps, millions rounded: " + ", ".join(
        f"{m}M {np.mean(v):.0f} ({len(v)})" for m, v in sorted(curve.items())))
    budgets = sorted(chosen[rules[0]])
    for rule in rules:
        for budget in budgets:
            rows = [chosen[rule][budget][s] for s in sorted(chosen[rule][budget])]
            means = " / ".join(f"{np.mean([r[m] for r in rows]):.0f}" for m in MEASURES)
            log(f"{rule:>6} {budget:>10,} (seeds {sorted(chosen[rule][budget])}): nominal / grid / holdouts / "
                f"deterministic {means}; chosen iterations {', '.join(str(r['iteration']) for r in rows)}")
        low, high = budgets[0], budgets[-1]
        both = sorted(set(chosen[rule][high]) & set(chosen[rule][low]))
        if low == high or len(both) < 2:
            continue
        for name in MEASURES:
            mean, se = paired_change([chosen[rule][high][s][name] for s in both],
                                     [chosen[rule][low][s][name] for s in both])
            line = f"{'':>8}{name} {low:,} -> {high:,}: {mean:+.0f} (se {se:.0f})"
            if rule != rules[0]:
                mean, se = paired_change([chosen[rule][high][s][name] for s in both],
                                         [chosen[rules[0]][high][s][name] for s in both])
                line += f"; at {high:,} against {rules[0]} {mean:+.0f} (se {se:.0f})"
            log(line)
