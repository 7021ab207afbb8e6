"""Does a configuration gain from budget? Nominal, grid and holdout returns of its agents at several budgets.

For each seed, trains one configuration (the `fast` preset with `--set` settings, as `rap train --set` takes
them) and evaluates its agent at each budget of `--budgets` the way the studies do: nominal, the 11 x 11
validation grid and holdouts A-H with sampled actions (REFERENCE 5: "stochastic rollouts"), plus the nominal
return with deterministic actions beside it. A budget-independent schedule (no learning rate annealed over the
run) trains one run per seed and extends it from budget to budget (`rap train --resume --total-steps`), so a
5M-step ladder costs one 5M-step run; an annealed schedule depends on the total budget, so each budget is a
run of its own. Resumable: a rung already in a seed's `ladder.json` is skipped, an interrupted run resumes.

    python benchmarks/budget_ladder.py --name adaptive-kl --num-adversaries 3 --seeds 0 1 2 3 4 \\
        --budgets 1000000 3000000 5000000 --set agent.anneal_lr=false --set agent.lr_target_kl=0.01 \\
        [--robot hopper] [--episodes 10] [--physics-threads 1] [--out runs/ladder]

Prints, per budget, the mean +- std over seeds of each measure, the seeds below 1000 on the nominal robot, the
agent's last policy std, and each measure's change from the lowest budget paired seed by seed (mean and
standard error); writes `<out>/<name>/summary.json`, over every seed of the folder (also those another process
ran). Choose settings on development seeds 0-4 by the grid mean (the paper's rule, REFERENCE 3) and report
seeds 5-9 only afterwards.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from rap.eval import SuiteOptions, load_run, run_suite
from rap.experiments.runs import carry_checkpoint
from rap.train.config import check_settings, make_config
from rap.train.run import read_metrics, resume_run, start_run
from rap.train.settings import parse_assignment
from rap.util.files import atomic_write_text

EVAL_SEED = 0  # the studies' eval_seed: every configuration meets the same initial states
MEASURES = ("nominal", "grid", "holdout", "nominal_deterministic")  # the printed summary's, per budget


def measure(target, episodes: int, num_threads: int | None = None, *, seed: int = EVAL_SEED,
            measures: tuple[str, ...] = MEASURES) -> dict[str, float]:
    """The studies' measures of an agent (sampled actions: nominal, grid and holdouts, each the mean over its
    settings), and its deterministic nominal return; `measures` a subset of them, `seed` the evaluation's."""
    out = {}
    for key in measures:
        suite, stochastic = ("nominal", False) if key == "nominal_deterministic" else (key, True)
        table = run_suite(target, suite, SuiteOptions(episodes=episodes, seed=seed, stochastic=stochastic),
                          num_threads=num_threads, progress=False).episodes
        out[key] = float(table.groupby("setting")["return"].mean().mean())
    return out


def evaluate(run_dir: Path, episodes: int) -> dict:
    """`measure` of the run's current agent.onnx, with its last policy std, entropy and env steps."""
    out = measure(load_run(str(run_dir)), episodes)
    rows = read_metrics(run_dir)
    out["agent_std"] = float(rows[-1].get("agent_std", np.nan))
    out["agent_entropy"] = float(rows[-1]["agent_entropy"])
    out["env_steps"] = int(rows[-1]["env_steps"])
    return out


def budget_depends_on_total(config) -> bool:
    """Whether the schedule depends on the total budget (a learning rate annealed over the run)."""
    return config.agent.anneal_lr or (config.num_adversaries > 0 and config.adversary.anneal_lr)


def climb(args, settings: dict, seed: int, budget: int) -> dict:
    """Train seed `seed` to `budget` (extending its run, or a run of its own when the schedule depends on the
    budget) and evaluate it; the rung is added to the seed's `ladder.json`, which is returned."""
    seed_dir = Path(args.out) / args.name / f"seed{seed}"
    seed_dir.mkdir(parents=True, exist_ok=True)
    path = seed_dir / "ladder.json"
    ladder = json.loads(path.read_text()) if path.exists() else {}
    if str(budget) in ladder:
        return ladder
    config = make_config(args.robot, num_adversaries=args.num_adversaries, total_steps=budget, seed=seed,
                         physics_threads=args.physics_threads, settings=settings)
    separate = budget_depends_on_total(config)
    tick = time.perf_counter()
    run_dir = seed_dir / (f"run{budget}" if separate else "run")
    if not run_dir.exists():
        start_run(config, run_dir, progress=False)
    else:
        resume_run(run_dir, progress=False, total_steps=None if separate else budget)
    ladder[str(budget)] = {**evaluate(run_dir, args.episodes), "seconds": round(time.perf_counter() - tick, 1)}
    if not separate:
        shutil.copy(run_dir / "agent.onnx", seed_dir / f"agent_{budget}.onnx")  # each rung's agent, kept
        # the run climbs on from its checkpoint, here or on another machine: git keeps it, as a study's unfinished
        # run's (docs/STUDY_DIR.md)
        carry_checkpoint(run_dir)
    atomic_write_text(path, json.dumps(ladder, indent=2))
    print(f"  seed {seed} at {budget:,}: " + ", ".join(f"{k} {v:.3g}" for k, v in ladder[str(budget)].items()),
          flush=True)
    return ladder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True, help="the configuration's folder under --out")
    parser.add_argument("--robot", default="hopper")
    parser.add_argument("--num-adversaries", type=int, default=3)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--budgets", nargs="+", type=int, default=[1_000_000, 3_000_000, 5_000_000])
    parser.add_argument("--set", dest="assignments", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per setting (the studies use 20)")
    parser.add_argument("--physics-threads", type=int, default=1)
    parser.add_argument("--out", default="runs/ladder")
    args = parser.parse_args()
    args.budgets = sorted(args.budgets)
    settings = check_settings(dict(parse_assignment(text) for text in args.assignments), from_text=True)
    print(f"{args.name}: {args.robot} with {args.num_adversaries} adversaries, settings {settings or 'none'}, seeds "
          f"{args.seeds}, budgets {args.budgets}, {args.episodes} sampled episodes per setting", flush=True)
    for budget in args.budgets:  # every seed at a budget before the next budget: the early rungs come first
        for seed in args.seeds:
            climb(args, settings, seed, budget)
    # the summary is the folder's, every seed's ladder.json in it: ladders run by several processes (seeds 0-4 and
    # 5-9 side by side, say) each leave the whole summary, not only their own seeds'
    summary = folder_summary(Path(args.out) / args.name)
    for budget, rungs in summary.items():
        parts = [f"{key} {np.mean(rungs[key]):.0f} +- {np.std(rungs[key]):.0f}" for key in MEASURES]
        below = sum(value < 1000 for value in rungs["nominal"])
        seeds = ", ".join(map(str, rungs["seeds"]))
        print(f"{int(budget):>10,} (seeds {seeds}): {', '.join(parts)}; nominal < 1000 on {below} of "
              f"{len(rungs['seeds'])} seeds; agent std {np.mean(rungs['agent_std']):.3f}", flush=True)
        for key, change in rungs.get("paired_change", {}).items():
            print(f"{'':>12}{key} paired from {int(change['from']):,}: {change['mean']:+.0f} (se {change['se']:.0f}, "
                  f"{len(change['seeds'])} seeds)", flush=True)
    atomic_write_text(Path(args.out) / args.name / "summary.json",
                      json.dumps({"settings": settings, "episodes": args.episodes, "budgets": summary}, indent=2))


def read_ladders(folder: Path) -> dict[int, dict]:
    """{seed: its ladder.json ({budget: {measure: value}})} of every `seed<k>/ladder.json` in `folder`."""
    ladders = {}
    for seed_dir in folder.glob("seed*"):
        if (seed_dir / "ladder.json").is_file() and seed_dir.name[4:].isdigit():
            ladders[int(seed_dir.name[4:])] = json.loads((seed_dir / "ladder.json").read_text())
    return ladders


def paired_change(after: list[float], before: list[float]) -> tuple[float, float]:
    """Mean and standard error of `after - before`, seed by seed (the same seeds in the same order, >= 2)."""
    changes = np.asarray(after, dtype=np.float64) - np.asarray(before, dtype=np.float64)
    return float(changes.mean()), float(changes.std(ddof=1) / np.sqrt(len(changes)))


def folder_summary(folder: Path) -> dict[str, dict]:
    """Per budget (as a string, ascending), over every `seed<k>/ladder.json` in `folder` that has it: the seeds
    and each measure's values in that order, and, from the second budget on, each of nominal, grid and holdout's
    change from the lowest budget, paired over the seeds that have both (mean, standard error, the seeds)."""
    ladders = read_ladders(folder)
    budgets = sorted({int(budget) for ladder in ladders.values() for budget in ladder})
    base = str(budgets[0]) if budgets else None
    summary = {}
    for budget in map(str, budgets):
        seeds = sorted(seed for seed, ladder in ladders.items() if budget in ladder)
        rungs = [ladders[seed][budget] for seed in seeds]
        entry = {"seeds": seeds, **{key: [rung[key] for rung in rungs] for key in rungs[0]}}
        paired = [seed for seed in seeds if base in ladders[seed]]
        if budget != base and len(paired) >= 2:
            entry["paired_change"] = {}
            for key in ("nominal", "grid", "holdout"):
                mean, se = paired_change([ladders[seed][budget][key] for seed in paired],
                                         [ladders[seed][base][key] for seed in paired])
                entry["paired_change"][key] = {"from": int(base), "seeds": paired, "mean": mean, "se": se}
        summary[budget] = entry
    return summary


if __name__ == "__main__":
    main()
