"""Budget ladders: does a configuration gain from budget? Its agents' measures at several budgets, seed by seed.

For each seed, one configuration (a preset with `--set` settings, as `rap train` takes them) is trained and its
delivered agent evaluated at each budget of the ladder, the rungs, the way the studies evaluate
(`rap_research.evaluate`). A budget-independent schedule (no learning rate annealed over the run) trains one
run per seed, `seed<k>/run/`, and extends it from rung to rung (`rap.train.run.resume_run(total_steps=...)`),
so a 5M-step ladder costs one 5M-step run; an annealed schedule depends on the total budget, so each rung is a
run of its own, `seed<k>/run<budget>/`.

The folder of one ladder (`<out>/<name>/`):

- `seed<k>/ladder.json`: {budget: the rung's figures}: the measures asked for, `delivered_std` (the delivered
  agent's action std, `rap_research.evaluate.agent_std`), `delivered_iteration` (the iteration that agent
  was trained to: policy.json's `selection`, DESIGN decision 12, or the last), `last_iterate_std` and
  `last_iterate_entropy` (metrics.csv's `agent_std` and `agent_entropy` of the rung's last iteration: the
  policy that ran its last rollout), `env_steps` and `seconds`. Rungs written before 25 Dec name the last two
  `agent_std` and `agent_entropy` and have no delivered figures; `read_ladders` reads both.
- `seed<k>/agent_<budget>.onnx`: the delivered agent at each rung of a one-run ladder.
- `summary.json`: per rung, every seed's figures and the paired change from the lowest rung.

Resuming, here or on a fresh clone: a rung already in ladder.json is skipped, and a run stopped between (or
inside) rungs continues from its checkpoint. While a seed has rungs left to climb, its run holds the `.gitignore`
of an unfinished study run (`!/checkpoint.npz`, `!/checkpoint.json`: rap.experiments.runs.carry_checkpoint), so
that a commit carries its checkpoint and a clone climbs on (docs/STUDY_DIR.md); once every rung the command
asks for is measured, its checkpoint and that file are deleted (`release_checkpoint`), so only unfinished
ladders keep checkpoints in git. A finished ladder can then not climb higher: a higher rung is a new ladder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rap.experiments.runs import carry_checkpoint, config_differences, read_json_object, release_checkpoint, trained_steps
from rap.experiments.spec import RunSpec
from rap.train.config import TrainConfig, make_config
from rap.train.run import finished_env_steps, read_config, read_metrics, resume_run, start_run
from rap.util.errors import UserError
from rap.util.interrupts import Interrupted

from rap_research.cache import LADDER, SUMMARY
from rap_research.evaluate import MEASURES, agent_std, check_measures, measure, paired_change, run_target

__all__ = ["LadderSpec", "compare_lines", "folder_summary", "parse_budgets", "read_ladders", "run_ladder",
           "summary_lines"]

RUN = "run"  # a one-run ladder's run directory in each seed's folder
CHECKPOINT = "checkpoint.npz"
# rungs before 25 Dec named the last iterate's figures as metrics.csv does
OLD_NAMES = {"agent_std": "last_iterate_std", "agent_entropy": "last_iterate_entropy"}
PAIRED = ("nominal", "grid", "holdout")  # the measures whose change from the lowest rung the summary pairs
# REFERENCE 6: published PPO at 1M steps, training-episode returns (CleanRL v4, 3 seeds; rl-baselines3-zoo, one run)
PUBLISHED_PPO_1M = {"hopper": "CleanRL 2383 +- 272, zoo 2410", "halfcheetah": "CleanRL 1443 +- 46, zoo 5819 (tuned)",
                    "ant": "zoo 1327"}
_BUDGET = re.compile(r"\s*(\d+(?:\.\d+)?)\s*([kKmM]?)\s*")


def parse_budgets(text: str) -> tuple[int, ...]:
    """'1000000,5000000' or '1M,5M' (k and M: thousands and millions of env steps) -> ascending env steps."""
    budgets = []
    for part in str(text).split(","):
        match = _BUDGET.fullmatch(part)
        value = float(match.group(1)) * {"": 1, "k": 1e3, "m": 1e6}[match.group(2).lower()] if match else 0
        if not match or value < 1 or value != int(value):
            raise UserError(f"budget {part.strip()!r} is not a whole positive number of env steps; give them as "
                            "--budgets 1000000,5000000 or --budgets 1M,5M")
        budgets.append(int(value))
    if len(set(budgets)) != len(budgets):
        raise UserError(f"--budgets {text} names a budget twice; give each rung once")
    return tuple(sorted(budgets))


@dataclasses.dataclass(frozen=True)
class LadderSpec:
    """What a `ladder` command asks for: one configuration, its seeds and its rungs (env steps, ascending)."""

    folder: Path
    robot: str
    num_adversaries: int
    preset: str
    settings: dict
    seeds: tuple[int, ...]
    budgets: tuple[int, ...]
    episodes: int
    measures: tuple[str, ...] = MEASURES
    physics_threads: int = 1

    def config(self, seed: int, budget: int) -> TrainConfig:
        return make_config(self.robot, num_adversaries=self.num_adversaries, total_steps=budget, seed=seed,
                           preset=self.preset, physics_threads=self.physics_threads, settings=self.settings)

    def rungs_left(self, seed: int) -> list[int]:
        ladder = LADDER.read(self.folder / f"seed{seed}")
        return [budget for budget in self.budgets if str(budget) not in ladder]


def budget_depends_on_total(config: TrainConfig) -> bool:
    """Whether the schedule depends on the total budget (a learning rate annealed over the run)."""
    return config.agent.anneal_lr or (config.num_adversaries > 0 and config.adversary.anneal_lr)


def _run_dir(spec: LadderSpec, seed: int, budget: int) -> Path:
    separate = budget_depends_on_total(spec.config(seed, budget))
    return spec.folder / f"seed{seed}" / (f"run{budget}" if separate else RUN)


def _check_seed(spec: LadderSpec, seed: int) -> None:
    """Refuse, before anything is trained or written, a rung this seed's runs cannot give: a run of another
    config, a rung below what its run has trained, or a climb for which the run has no checkpoint."""
    for budget in spec.rungs_left(seed):
        run_dir = _run_dir(spec, seed, budget)
        if not run_dir.is_dir() or not any(run_dir.iterdir()):
            continue
        stored = read_json_object(run_dir / "config.json")
        if stored is None:
            raise UserError(f"{run_dir} has no readable config.json; delete the directory to train that run anew")
        # the budget and the thread count are the ladder's to change: one climbs, the other changes speed only
        wanted = dataclasses.replace(spec.config(seed, budget), total_steps=stored.get("total_steps", budget),
                                     physics_threads=stored.get("physics_threads", spec.physics_threads))
        differing = config_differences(RunSpec("", "", str(run_dir), wanted, (), spec.episodes, True, 0), stored)
        if differing:
            raise UserError(f"{run_dir} was trained with another config ({', '.join(differing)} differ): give the "
                            "ladder's own --env, --num-adversaries, --preset, --set and --config (its folder's "
                            "README says them), or another --name")
        per_iteration = wanted.samples_per_iteration
        trained = trained_steps(run_dir) // per_iteration
        wanted_iterations = spec.config(seed, budget).num_iterations
        if trained > wanted_iterations:
            raise UserError(f"{run_dir} has trained {trained * per_iteration:,} env steps, past the rung of "
                            f"{budget:,}: a ladder climbs, it cannot measure a rung below its run")
        if trained < wanted_iterations and not (run_dir / CHECKPOINT).exists() and (run_dir / "done.json").exists():
            raise UserError(f"{run_dir} has no checkpoint to climb to {budget:,} from: its ladder finished and "
                            "released it (only unfinished ladders keep checkpoints); climb higher in a new ladder "
                            "(another --name)")


def _delivered_iteration(rows: list[dict], iterations: int) -> int:
    """The iteration of the agent a run delivered after `iterations` iterations: the best validated one so far
    (metrics.csv's `validation_best_iteration` at the last validation up to then), else the last iterate."""
    validated = [row for row in rows if row["iteration"] <= iterations
                 and not math.isnan(row.get("validation_best_iteration", math.nan))]
    return int(validated[-1]["validation_best_iteration"]) if validated else iterations


def _agent_file(run_dir: Path, budget: int) -> Path:
    """The rung's delivered agent: a one-run ladder's copy of it, or the agent of the rung's own run."""
    return run_dir.parent / f"agent_{budget}.onnx" if run_dir.name == RUN else run_dir / "agent.onnx"


def rung_figures(spec: LadderSpec, run_dir: Path, budget: int, rung: dict) -> dict:
    """`rung` with the figures it lacks: the measures `spec` asks for and the std of the rung's delivered agent,
    and, from metrics.csv, the iteration that agent comes from and the rung's last iterate's std and entropy."""
    config = read_config(run_dir)
    missing = tuple(key for key in spec.measures if key not in rung)
    if missing or "delivered_std" not in rung:
        target = run_target(_agent_file(run_dir, budget), config)
        rung.update(measure(target, spec.episodes, spec.physics_threads, measures=missing))
        rung["delivered_std"] = agent_std(target, spec.episodes, spec.physics_threads)
    if "delivered_iteration" not in rung:
        iterations = dataclasses.replace(config, total_steps=budget).num_iterations
        rows = read_metrics(run_dir)
        last = [row for row in rows if row["iteration"] == iterations]
        if not last:
            raise UserError(f"{run_dir}/metrics.csv has no row of iteration {iterations:,}, the rung of {budget:,}")
        rung.update(delivered_iteration=_delivered_iteration(rows, iterations),
                    last_iterate_std=float(last[0].get("agent_std", math.nan)),
                    last_iterate_entropy=float(last[0].get("agent_entropy", math.nan)),
                    env_steps=int(last[0]["env_steps"]))
    return rung


def climb(spec: LadderSpec, seed: int, budget: int, log: Callable[[str], None]) -> None:
    """Train seed `seed` to `budget` (extending its run, or a run of its own when the schedule depends on the
    budget) and add the rung to the seed's ladder.json; a rung already there only gets the figures it lacks."""
    seed_dir = spec.folder / f"seed{seed}"
    ladder = LADDER.read(seed_dir)
    recorded = {OLD_NAMES.get(key, key): value for key, value in ladder.get(str(budget), {}).items()}
    run_dir = _run_dir(spec, seed, budget)
    one_run = run_dir.name == RUN
    tick = time.perf_counter()
    if not recorded:
        try:
            if not run_dir.is_dir() or not any(run_dir.iterdir()):
                start_run(spec.config(seed, budget), run_dir, progress=False, before_training=carry_checkpoint)
            elif finished_env_steps(run_dir, budget if one_run else None) is None:
                carry_checkpoint(run_dir)  # a run of a ladder from before the mark gets it here
                resume_run(run_dir, progress=False, total_steps=budget if one_run else None)
        except Interrupted as stopped:
            raise Interrupted(f"{stopped.message.split(':', 1)[0]}: {stopped.summary}; the ladder goes on from "
                              "there, here or in a clone of a commit made now, with the same command",
                              stopped.signum, stopped.summary) from None
        if one_run:
            shutil.copy(run_dir / "agent.onnx", _agent_file(run_dir, budget))  # each rung's agent, kept
    if not _agent_file(run_dir, budget).exists():  # measured before rung agents were kept: left as it is
        log(f"  seed {seed} at {budget:,}: no {_agent_file(run_dir, budget).name} to measure the figures it lacks")
        return
    rung = rung_figures(spec, run_dir, budget, dict(recorded))
    if rung == recorded:
        return
    rung.setdefault("seconds", round(time.perf_counter() - tick, 1))
    ladder[str(budget)] = rung
    LADDER.write(seed_dir, ladder)
    if not one_run:
        release_checkpoint(run_dir)  # a run of its own, trained and measured: nothing climbs on from it
    log(f"  seed {seed} at {budget:,}: " + ", ".join(f"{key} {value:.3g}" for key, value in rung.items()))


def run_ladder(spec: LadderSpec, log: Callable[[str], None]) -> dict:
    """Climb every seed to every rung of `spec`, every seed at a rung before the next rung (the early rungs come
    first), and release each seed's checkpoint once its rungs are measured; returns the folder's summary,
    written to summary.json. Everything is checked before anything is trained."""
    for seed in spec.seeds:
        _check_seed(spec, seed)
    for budget in spec.budgets:
        for seed in spec.seeds:
            climb(spec, seed, budget, log)
            if budget == spec.budgets[-1]:  # every rung asked for is measured: the ladder is finished
                release_checkpoint(spec.folder / f"seed{seed}" / RUN)
    summary = folder_summary(spec.folder)
    SUMMARY.write(spec.folder, {"settings": spec.settings, "episodes": spec.episodes, "budgets": summary})
    return summary


# ---------------------------------------------------------------------------------------------- reading
def read_ladders(folder: Path) -> dict[int, dict[str, dict]]:
    """{seed: {budget: the rung's figures}} of every `seed<k>/ladder.json` in `folder`, the figures of rungs
    before 25 Dec under today's names (OLD_NAMES). A UserError when there is none: not a ladder folder."""
    folder = Path(folder)
    ladders = {}
    for seed_dir in folder.glob("seed*"):
        if seed_dir.name[4:].isdigit() and LADDER.path(seed_dir).is_file():
            ladders[int(seed_dir.name[4:])] = {
                budget: {OLD_NAMES.get(key, key): value for key, value in rung.items()}
                for budget, rung in LADDER.read(seed_dir).items()}
    if not ladders:
        raise UserError(f"{folder} holds no seed<k>/{LADDER.name}: not a ladder folder (`python -m rap_research "
                        "ladder --name NAME --out DIR` makes DIR/NAME)")
    return dict(sorted(ladders.items()))


def folder_summary(folder: Path) -> dict[str, dict]:
    """Per budget (as a string, ascending), over every seed of `folder` that has the rung: the seeds, each
    figure's values in that order (None where a seed's rung lacks it), and, from the second budget on, the
    change of each of nominal, grid and holdout from the lowest budget, paired over the seeds with both (mean,
    standard error, the seeds). Reads every seed's ladder.json, also those another process climbs."""
    ladders = read_ladders(folder)
    budgets = sorted({int(budget) for ladder in ladders.values() for budget in ladder})
    base = str(budgets[0])
    summary = {}
    for budget in map(str, budgets):
        seeds = [seed for seed, ladder in ladders.items() if budget in ladder]
        rungs = [ladders[seed][budget] for seed in seeds]
        keys = list(dict.fromkeys(key for rung in rungs for key in rung))
        entry = {"seeds": seeds, **{key: [rung.get(key) for rung in rungs] for key in keys}}
        if budget != base:
            for key in PAIRED:
                paired = [seed for seed in seeds if key in ladders[seed][budget] and key in ladders[seed].get(base, {})]
                if len(paired) >= 2:
                    mean, se = paired_change([ladders[seed][budget][key] for seed in paired],
                                             [ladders[seed][base][key] for seed in paired])
                    entry.setdefault("paired_change", {})[key] = {"from": int(base), "seeds": paired, "mean": mean,
                                                                  "se": se}
        summary[budget] = entry
    return summary


def _mean_of(values: list) -> float | None:
    known = [value for value in values if value is not None]
    return float(np.mean(known)) if known else None


def summary_lines(summary: dict[str, dict]) -> list[str]:
    """The summary as printed: per rung the mean +- std over seeds of each measure, the seeds below 1000 on the
    nominal robot, the delivered agent's std (and the last iterate's), and each paired change."""
    lines = []
    for budget, rungs in summary.items():
        parts = [f"{key} {np.mean(rungs[key]):.0f} +- {np.std(rungs[key]):.0f}" for key in MEASURES
                 if key in rungs and None not in rungs[key]]
        if "nominal" in rungs and None not in rungs["nominal"]:
            parts.append(f"nominal < 1000 on {sum(v < 1000 for v in rungs['nominal'])} of {len(rungs['seeds'])} "
                         "seeds")
        delivered, last = _mean_of(rungs.get("delivered_std", [])), _mean_of(rungs.get("last_iterate_std", []))
        unknown = sum(value is None for value in rungs.get("delivered_std", [None] * len(rungs["seeds"])))
        std = f"delivered agent's std {delivered:.3f}" if delivered is not None else "delivered agent's std not recorded"
        if delivered is not None and unknown:
            std += f" ({unknown} seeds not recorded)"
        if last is not None:
            std += f", last iterate's {last:.3f}"
        lines.append(f"{int(budget):>10,} (seeds {', '.join(map(str, rungs['seeds']))}): {', '.join(parts)}; {std}")
        for key, change in rungs.get("paired_change", {}).items():
            lines.append(f"{'':>12}{key} paired from {int(change['from']):,}: {change['mean']:+.0f} "
                         f"(se {change['se']:.0f}, {len(change['seeds'])} seeds)")
    return lines


def compare_lines(candidate: Path, baseline: Path, budget: int, seeds: tuple[int, ...] | None) -> list[str]:
    """Two ladders at one rung, paired seed by seed: each measure's means with their per-seed values and the
    candidate's change (mean, standard error) over the seeds both have (or `seeds`), and both std figures."""
    rungs = [{seed: ladder[str(budget)] for seed, ladder in read_ladders(folder).items() if str(budget) in ladder}
             for folder in (candidate, baseline)]
    seeds = seeds or tuple(sorted(set(rungs[0]) & set(rungs[1])))
    missing = [f"{folder.name} seed {seed}" for folder, rung in zip((candidate, baseline), rungs) for seed in seeds
               if seed not in rung]
    if len(seeds) < 2 or missing:
        raise UserError(f"need at least 2 seeds that both ladders have at {budget:,}; missing "
                        f"{', '.join(missing) or 'seeds'}")
    lines = [f"{candidate.name} against {baseline.name} at {budget:,}, seeds {list(seeds)}"]
    for key in MEASURES:
        if not all(key in rung[seed] for rung in rungs for seed in seeds):
            continue
        values = [[rung[seed][key] for seed in seeds] for rung in rungs]
        mean, se = paired_change(*values)
        shown = [f"{np.mean(v):.0f} ({', '.join(f'{x:.0f}' for x in v)})" for v in values]
        lines.append(f"{key}: {shown[0]} against {shown[1]}: paired {mean:+.0f} (se {se:.0f})")
    for key, label in (("delivered_std", "delivered agent's std"), ("last_iterate_std", "last iterate's std")):
        means = [_mean_of([rung[seed].get(key) for seed in seeds]) for rung in rungs]
        lines.append(f"{label}: " + " against ".join("not recorded" if m is None else f"{m:.3f}" for m in means))
    return lines
