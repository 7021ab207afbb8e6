"""How much of a ladder's change between two rungs is the evaluation's own draw?

A ladder (`benchmarks/budget_ladder.py`) measures each rung's agent once, on evaluation seed 0 (the studies'
eval_seed): 10 sampled episodes a setting. The paired change between two rungs then carries two noises, the
training seeds' and that one draw of initial states and action noise. This script evaluates each seed's rung
agents (`seed<k>/agent_<budget>.onnx`) again, exactly as the ladder does, on other evaluation seeds, and
prints the change on each draw and on the agents' means over all draws (their evaluation noise averaged out,
the training seeds' left):

    python benchmarks/rung_draws.py results/budget-ladder/ppo-validated [--eval-seeds 0 1 2 ...]
        [--budgets 1000000 5000000] [--measures nominal holdout nominal_deterministic] [--seeds 0 1] [--threads 1]

Evaluation seed 0 must give the ladder's own figures (ladder.json): the script checks it, so the draws are the
ladder's evaluation and nothing else. A seed whose two rung agents are the same file (the run kept its earlier
agent, docs/DESIGN.md decision 12) changes by exactly zero on every draw; it is evaluated once. Figures are
cached per seed and agent (`seed<k>/rung_draws.json`, keyed by the agent file's SHA-256), so two processes can
share a folder's seeds. The grid (1,210 episodes a draw) is the costly measure, the holdouts 80 episodes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from rap.train.run import read_config
from rap.util.files import atomic_write_text

from budget_ladder import MEASURES, measure, paired_change, read_ladders  # the ladders' evaluation
from choose_validated import cached, run_target  # a lone agent file with its run's clamp, as `rap eval` takes it

LADDER_TOLERANCE = 1e-6  # seed 0 against ladder.json: the same episodes, summed in another order at most


def agent_key(path: Path, episodes: int) -> str:
    """An agent's cache entry: its file's content (two rungs holding the same agent share it) and the episodes."""
    return f"{hashlib.sha256(path.read_bytes()).hexdigest()[:16]}-{episodes}ep"


def draws_of(seed_dir: Path, budget: int, eval_seeds: list[int], measures: list[str], episodes: int,
             threads: int) -> dict[int, dict[str, float]]:
    """{eval seed: {measure: value}} of the seed's rung agent at `budget`, evaluated where not cached."""
    path = seed_dir / f"agent_{budget}.onnx"
    cache_path = seed_dir / "rung_draws.json"
    cache = cached(cache_path)
    entry = cache.setdefault(agent_key(path, episodes), {})
    target = None
    for eval_seed in eval_seeds:
        missing = [key for key in measures if key not in entry.get(str(eval_seed), {})]
        if missing:
            if target is None:
                target = run_target(path, read_config(seed_dir / "run"))
            entry.setdefault(str(eval_seed), {}).update(
                measure(target, episodes, threads, seed=eval_seed, measures=tuple(missing)))
            atomic_write_text(cache_path, json.dumps(cache, indent=1, sort_keys=True) + "\n")
    return {eval_seed: {key: entry[str(eval_seed)][key] for key in measures} for eval_seed in eval_seeds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path, help="a budget ladder's folder (results/budget-ladder/<name>)")
    parser.add_argument("--budgets", nargs=2, type=int, help="the two rungs (default: the lowest and highest)")
    parser.add_argument("--eval-seeds", nargs="+", type=int, default=list(range(10)))
    parser.add_argument("--measures", nargs="+", choices=MEASURES, default=["nominal", "holdout",
                                                                            "nominal_deterministic"])
    parser.add_argument("--seeds", nargs="+", type=int, help="default: every seed with both rungs")
    parser.add_argument("--episodes", type=int, default=10, help="per setting, as the ladders (default 10)")
    parser.add_argument("--threads", type=int, default=1, help="physics threads of each evaluation")
    args = parser.parse_args()
    ladders = read_ladders(args.folder)
    rungs = sorted({int(budget) for ladder in ladders.values() for budget in ladder})
    budgets = args.budgets or (rungs[:1] + rungs[-1:])
    if args.budgets and budgets[0] == budgets[1]:
        raise SystemExit(f"rung_draws: --budgets gives {budgets[0]:,} twice; give two rungs, LOW HIGH")
    if len(budgets) < 2 or budgets[0] == budgets[1]:
        raise SystemExit(f"rung_draws: {args.folder} has no two rungs to compare; give --budgets LOW HIGH")
    seeds = args.seeds or sorted(s for s, l in ladders.items() if all(str(b) in l for b in budgets))
    missing = [s for s in seeds if s not in ladders or not all(str(b) in ladders[s] for b in budgets)]
    if len(seeds) < 2 or missing:
        raise SystemExit(f"rung_draws: need >= 2 seeds with both rungs {budgets}; missing {missing or 'seeds'}")

    summary = args.folder / "summary.json"  # budget_ladder.py's, with the episodes it evaluated
    ladder_episodes = json.loads(summary.read_text()).get("episodes") if summary.exists() else None
    # figures[seed][budget][eval_seed][measure]
    figures = {}
    for seed in seeds:
        seed_dir = args.folder / f"seed{seed}"
        figures[seed] = {b: draws_of(seed_dir, b, args.eval_seeds, args.measures, args.episodes, args.threads)
                         for b in budgets}
        if 0 in args.eval_seeds and args.episodes == ladder_episodes:
            for b in budgets:
                for key in args.measures:
                    own, again = ladders[seed][str(b)][key], figures[seed][b][0][key]
                    if not math.isclose(own, again, rel_tol=LADDER_TOLERANCE):
                        raise SystemExit(f"rung_draws: seed {seed}'s agent at {b:,} gives {key} {again:.6g} on "
                                         f"evaluation seed 0, its ladder.json {own:.6g}: not the ladder's evaluation")
        print(f"  seed {seed} evaluated", flush=True)

    low, high = budgets
    print(f"{args.folder.name}: rungs {low:,} and {high:,}, seeds {seeds}, evaluation seeds {args.eval_seeds}, "
          f"{args.episodes} sampled episodes a setting")
    for key in args.measures:
        print(f"\n{key}: per evaluation seed, mean at {low:,} / at {high:,} / paired change (se), seeds that rose")
        changes = []
        for eval_seed in args.eval_seeds:
            before = [figures[s][low][eval_seed][key] for s in seeds]
            after = [figures[s][high][eval_seed][key] for s in seeds]
            mean, se = paired_change(after, before)
            changes.append(mean)
            rose = sum(a > b for a, b in zip(after, before))
            print(f"  {eval_seed:>3}: {np.mean(before):.0f} / {np.mean(after):.0f} / {mean:+.0f} ({se:.0f}), {rose}")
        before = [np.mean([figures[s][low][e][key] for e in args.eval_seeds]) for s in seeds]
        after = [np.mean([figures[s][high][e][key] for e in args.eval_seeds]) for s in seeds]
        mean, se = paired_change(after, before)
        print(f"  over the draws: the change {np.mean(changes):+.0f}, from {min(changes):+.0f} to {max(changes):+.0f}"
              f" (sd {np.std(changes, ddof=1):.0f}), negative on {sum(c < 0 for c in changes)} of {len(changes)}")
        print(f"  the agents' means over the {len(args.eval_seeds)} draws: {np.mean(before):.0f} / {np.mean(after):.0f}"
              f" / {mean:+.0f} (se {se:.0f}); per seed "
              + ", ".join(f"{s} {a - b:+.0f}" for s, a, b in zip(seeds, after, before)))


if __name__ == "__main__":
    main()
