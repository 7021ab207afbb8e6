"""How much of a ladder's change between two rungs is the evaluation's own draw?

A ladder measures each rung's agent once, on evaluation seed 0 (the studies' eval_seed). The paired change
between two rungs then carries two noises, the training seeds' and that one draw of initial states and action
noise. `draws` evaluates each seed's rung agents (`seed<k>/agent_<budget>.onnx`) again, exactly as the ladder
does (`rap_research.evaluate.measure`), on other evaluation seeds, and prints the change on each draw and on
the agents' means over all draws (their evaluation noise averaged out, the training seeds' left).

Evaluation seed 0 must give the ladder's own figures (ladder.json): it is checked, so the draws are the
ladder's evaluation and nothing else. A seed whose two rung agents are the same file (the run kept its earlier
agent, DESIGN decision 12) changes by exactly zero on every draw; it is evaluated once, since the figures are
cached by the agent file's content (`rap_research.cache.DRAWS`). The grid (1,210 episodes a draw) is the costly
measure, the holdouts 80 episodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rap.train.run import read_config
from rap.util.errors import UserError

from rap_research.cache import DRAWS, SUMMARY, agent_key
from rap_research.evaluate import measure, paired_change, run_target
from rap_research.ladder import read_ladders

__all__ = ["rung_draws"]

LADDER_TOLERANCE = 1e-6  # seed 0 against ladder.json: the same episodes, summed in another order at most


def draws_of(seed_dir: Path, budget: int, eval_seeds: list[int], measures: tuple[str, ...], episodes: int,
             threads: int) -> dict[int, dict[str, float]]:
    """{eval seed: {measure: value}} of the seed's rung agent at `budget`, evaluated where not cached."""
    path = seed_dir / f"agent_{budget}.onnx"
    if not path.is_file():
        raise UserError(f"{path} does not exist: `draws` evaluates the rung agents of a one-run ladder")
    cache = DRAWS.read(seed_dir)
    entry = cache.setdefault(agent_key(path, episodes), {})
    target = None
    for eval_seed in eval_seeds:
        missing = tuple(key for key in measures if key not in entry.get(str(eval_seed), {}))
        if missing:
            target = target or run_target(path, read_config(seed_dir / "run"))
            entry.setdefault(str(eval_seed), {}).update(measure(target, episodes, threads, seed=eval_seed,
                                                                measures=missing))
            DRAWS.write(seed_dir, cache)
    return {eval_seed: {key: entry[str(eval_seed)][key] for key in measures} for eval_seed in eval_seeds}


def rung_draws(folder: Path, budgets: tuple[int, ...] | None, eval_seeds: list[int], measures: tuple[str, ...],
               seeds: tuple[int, ...] | None, episodes: int, threads: int, log: Callable[[str], None]) -> None:
    """Evaluate the rung agents of `folder` at two rungs (default: its lowest and highest) on `eval_seeds` and
    print, per measure, the paired change on each draw and on the agents' means over the draws."""
    ladders = read_ladders(folder)
    rungs = sorted({int(budget) for ladder in ladders.values() for budget in ladder})
    if budgets is not None and len(budgets) != 2:
        raise UserError(f"--budgets takes two different rungs, LOW,HIGH; got {', '.join(map(str, budgets))}")
    budgets = budgets or tuple(rungs[:1] + rungs[-1:])
    if len(budgets) < 2 or budgets[0] == budgets[1]:
        raise UserError(f"{folder} has no two rungs to compare; give --budgets LOW,HIGH")
    seeds = seeds or tuple(s for s, ladder in ladders.items() if all(str(b) in ladder for b in budgets))
    missing = [s for s in seeds if s not in ladders or not all(str(b) in ladders[s] for b in budgets)]
    if len(seeds) < 2 or missing:
        raise UserError(f"need at least 2 seeds with both rungs {budgets[0]:,} and {budgets[1]:,}; missing "
                        f"{', '.join(map(str, missing)) or 'seeds'}")
    ladder_episodes = SUMMARY.read(folder).get("episodes")  # the episodes the ladder evaluated with
    figures = {}  # [seed][budget][eval seed][measure]
    for seed in seeds:
        seed_dir = folder / f"seed{seed}"
        figures[seed] = {b: draws_of(seed_dir, b, eval_seeds, measures, episodes, threads) for b in budgets}
        if 0 in eval_seeds and episodes == ladder_episodes:
            for b in budgets:
                for key in measures:
                    own, again = ladders[seed][str(b)].get(key), figures[seed][b][0][key]
                    if own is not None and not math.isclose(own, again, rel_tol=LADDER_TOLERANCE):
                        raise UserError(f"seed {seed}'s agent at {b:,} gives {key} {again:.6g} on evaluation seed "
                                        f"0, its ladder.json {own:.6g}: not the ladder's evaluation")
        log(f"  seed {seed} evaluated")

    low, high = budgets
    log(f"{folder.name}: rungs {low:,} and {high:,}, seeds {list(seeds)}, evaluation seeds {eval_seeds}, "
        f"{episodes} sampled episodes a setting")
    for key in measures:
        log(f"\n{key}: per evaluation seed, mean at {low:,} / at {high:,} / paired change (se), seeds that rose")
        changes = []
        for eval_seed in eval_seeds:
            before = [figures[s][low][eval_seed][key] for s in seeds]
            after = [figures[s][high][eval_seed][key] for s in seeds]
            mean, se = paired_change(after, before)
            changes.append(mean)
            rose = sum(a > b for a, b in zip(after, before))
            log(f"  {eval_seed:>3}: {np.mean(before):.0f} / {np.mean(after):.0f} / {mean:+.0f} ({se:.0f}), {rose}")
        before = [np.mean([figures[s][low][e][key] for e in eval_seeds]) for s in seeds]
        after = [np.mean([figures[s][high][e][key] for e in eval_seeds]) for s in seeds]
        mean, se = paired_change(after, before)
        spread = f" (sd {np.std(changes, ddof=1):.0f})" if len(changes) > 1 else ""
        log(f"  over the draws: the change {np.mean(changes):+.0f}, from {min(changes):+.0f} to {max(changes):+.0f}"
            f"{spread}, negative on {sum(c < 0 for c in changes)} of {len(changes)}")
        log(f"  the agents' means over the {len(eval_seeds)} draws: {np.mean(before):.0f} / {np.mean(after):.0f} / "
            f"{mean:+.0f} (se {se:.0f}); per seed " + ", ".join(f"{s} {a - b:+.0f}" for s, a, b in zip(seeds, after,
                                                                                                     before)))
