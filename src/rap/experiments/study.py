"""Running a study into a directory: study.json, optional hyper-parameter selection, runs, swaps, report.

Re-running the same command continues where an interrupted one stopped: finished runs are skipped (their files
stay untouched), unfinished ones resume from their last checkpoint, missing evaluations and swaps are made.
A different study in the same directory is refused, naming what differs, and so is a non-empty directory that
holds no study.json (a run directory, say): a study is never mixed into other files.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from rap.experiments.backends import Backend, Job, make_backend
from rap.experiments.progress import StudyProgress
from rap.experiments.runs import (SwapSpec, carry_checkpoint, config_differences, read_json_object,
                                  release_checkpoint, run_is_finished, run_one, run_swap, swap_is_current)
from rap.experiments.spec import RunSpec, StudySpec, parse_environment, parse_method, plan_hparam_trials, plan_runs
from rap.report import build_report
from rap.util.errors import UserError
from rap.util.files import atomic_write_text, check_output_dir, file_lock
from rap.util.names import STUDY_FORMAT
from rap.util.text import action_mode, counted

__all__ = ["STUDY_FILE", "StudyFailed", "StudyOutcome", "redo_lines", "run_study", "select_hparams"]

STUDY_FILE = "study.json"


class StudyFailed(RuntimeError):
    """Some jobs of a study failed; the message lists them (one line each) after a one-line summary."""


@dataclass
class StudyOutcome:
    """What a `run_study` call did: counts of runs trained, skipped (already finished), swaps computed."""

    study_dir: Path
    runs: int = 0
    trained: int = 0
    skipped: int = 0
    swaps: int = 0
    report: Path | None = None


@contextlib.contextmanager
def _study_lock(study_dir: Path):
    """One `rap experiment` per study directory at a time (`.study.lock`, deleted when the study ends; the lock
    dies with its process)."""
    def busy() -> UserError:
        return UserError(f"another `rap experiment` is running on {study_dir}; wait for it to end, or use another "
                         "--out")

    with file_lock(study_dir / ".study.lock", 0, busy):
        yield


def _check_study_file(study: StudySpec, path: Path) -> dict[str, tuple]:
    """The evaluation options in which the study.json at `path` differs from `study` ({field: (there, here)};
    empty: the same study); UserError when it holds another study, one whose runs train otherwise."""
    try:
        stored = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserError(f"{path} is not valid JSON ({error.msg}); restore it or use another --out") from None
    if not isinstance(stored, dict) or stored.get("format") != STUDY_FORMAT:
        raise UserError(f"{path} is not a rap study file ({STUDY_FORMAT}); use another --out")
    changed = study.changed_fields(stored.get("study", {}))
    training = set(changed) - study.evaluation_fields
    differences = "; ".join(f"{key}: {there!r} there, {here!r} here" for key, (there, here) in changed.items())
    if training - GROWTH_FIELDS:
        raise UserError(f"{path.parent} holds another study ({differences}); repeat the original "
                        "command to continue it, or use another --out")
    if training:
        planned = {run.relative_dir for run in plan_runs(study)}
        lost = [run for run in stored.get("runs", []) if run not in planned]
        if lost:
            raise UserError(f"{path.parent} holds runs this study lacks ({_listed(lost[:3])}"
                            f"{', ...' if len(lost) > 3 else ''}; {differences}): a study may grow by "
                            "environments, methods or seeds, not lose runs; keep them in the study, or use another "
                            "--out")
    return changed


# StudySpec fields whose change may only add runs: each run the study holds keeps its place and config (a run
# whose config differs is refused when it is reached, rap.experiments.runs._check_config), so the study grows
GROWTH_FIELDS = frozenset({"environments", "methods", "seeds", "method_seeds"})


def _check_study_dir(study: StudySpec, study_dir: Path) -> dict[str, tuple] | None:
    """None where `study_dir` is new or empty; where it holds this study already, the evaluation options that
    differ from its study.json ({} for none: `_check_study_file`). UserError when it holds another study, or
    anything else (a run directory, other files), which a study must not be mixed into."""
    study_file = study_dir / STUDY_FILE
    if study_file.exists():
        return _check_study_file(study, study_file)
    if study_dir.is_dir():
        # a lock file alone is what a study killed before writing study.json leaves
        others = sorted(p.name for p in study_dir.iterdir() if p.name != ".study.lock")
        if others:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise UserError(f"{study_dir} is not empty ({shown}) and holds no {STUDY_FILE}, so it is not this "
                            "study's directory; give a new or empty directory as --out, or the one of this study "
                            "to continue it")
    return None


def _listed(values) -> str:
    return ", ".join(map(str, values)) or "none"


def redo_lines(study: StudySpec, changed: dict[str, tuple], study_runs_before: list[str] | None = None) -> list[str]:
    """One line per changed option: an evaluation option (`StudySpec.evaluation_fields`) with what this
    invocation redoes for it (nothing is retrained), or a growth field (GROWTH_FIELDS) with the runs it adds
    (`study_runs_before`: the run directories study.json listed)."""
    runs = plan_runs(study)
    swaps = plan_swaps(study, runs)
    lines = []
    for key, (there, here) in changed.items():
        head = f"{key}: {there!r} there, {here!r} here: "
        if key in GROWTH_FIELDS:
            lines.append(head + "grows the study")
            continue
        if key in ("episodes", "stochastic", "eval_seed"):
            what = (f"re-evaluates every suite of {counted(len(runs), 'run')}"
                    + (f" and recomputes {counted(len(swaps), 'swap matrix', 'swap matrices')}" if swaps else ""))
        elif key == "suites":
            added = [name for name in here if name not in there]
            removed = [name for name in there if name not in here]
            parts = [f"evaluates {name} on {counted(sum(name in run.suites for run in runs), 'run')}"
                     for name in added]
            if removed:
                parts.append(f"no longer evaluates {_listed(removed)} (results already in the runs' eval/ stay, "
                             "and the report still shows them)")
            what = "; ".join(parts) or "the same suites in another order: nothing to redo"
        elif key == "suite_options":
            entries = [entry for entry in {**(there or {}), **(here or {})}
                       if (there or {}).get(entry) != (here or {}).get(entry) and entry in study.suites]
            what = "; ".join(f"re-evaluates {entry} on {counted(sum(entry in run.suites for run in runs), 'run')}"
                             for entry in entries) or "no suite of the study changes its coverage: nothing to redo"
        elif key == "swap_methods":
            removed = [method for method in there if method not in here]
            what = (f"computes the swap matrices of {_listed([m for m in here if m not in there])}"
                    + (f"; those of {_listed(removed)} stay in swap/ and in the report" if removed else ""))
        else:  # attack_steps, attack_seeds, attack_methods, attack_adversaries
            attacked = [run for run in runs if any(name.startswith("attack") for name in run.suites)]
            what = (f"trains fresh attackers and re-evaluates the attack suite of {counted(len(attacked), 'run')} "
                    f"({_listed(study.attack_methods)}) where its results were made otherwise" if attacked else
                    "no run is attacked (attack_methods is empty): nothing to redo")
        lines.append(head + what + "; nothing is retrained")
    if set(changed) & GROWTH_FIELDS:
        held = set(study_runs_before or ())
        new_runs = [run.relative_dir for run in runs if run.relative_dir not in held]
        shown = _listed(new_runs[:3]) + (", ..." if len(new_runs) > 3 else "")
        lines.append(f"the grown study adds {counted(len(new_runs), 'run')} ({shown}), to be trained or adopted "
                     f"(--adopt), and keeps the {counted(len(runs) - len(new_runs), 'run')} it holds"
                     + ("; swap matrices whose runs changed are recomputed" if swaps else ""))
    return lines


def _write_study_file(study: StudySpec, path: Path) -> None:
    record = {"format": STUDY_FORMAT, "study": study.to_dict(),
              "runs": [run.relative_dir for run in plan_runs(study)]}
    atomic_write_text(path, json.dumps(record, indent=2) + "\n")


def _failure_line(job: Job, error: BaseException) -> str:
    """`label: first line of the message` for a UserError (its message says it all), else
    `label: ErrorType: first line of the message`."""
    message = str(error).strip()
    first = message.splitlines()[0] if message else ""
    if isinstance(error, UserError) and first:
        return f"{job.label}: {first}"
    return f"{job.label}: {type(error).__name__}" + (f": {first}" if first else "")


def run_job(run: RunSpec, study_dir: Path) -> Job:
    """The job that trains and evaluates `run` in its directory under `study_dir`, with the CPUs it takes (its
    physics threads, at least 2: the learner's update runs beside them). `rap experiment --plan` prices it."""
    config = run.config
    return Job(run.label, run_one, (run, str(study_dir / run.relative_dir)),
               cpus=max(config.physics_threads, 2), run_dir=study_dir / run.relative_dir)


def _steps_of(run: RunSpec) -> int:
    return run.config.num_iterations * run.config.samples_per_iteration


def _execute_runs(backend: Backend, runs: list[RunSpec], study_dir: Path, outcome: StudyOutcome, *, desc: str,
                  progress: bool, log) -> list[str]:
    """Run every unfinished run of `runs`; returns one line per failed run."""
    finished = {study_dir / r.relative_dir for r in runs if run_is_finished(r, study_dir / r.relative_dir)}
    # git keeps the checkpoints of unfinished runs, and only theirs (docs/STUDY_DIR.md): a finished run may have
    # stopped between its evaluation and its checkpoint's deletion, and an unfinished one may come from a rap
    # before the marks (marked here, before any job starts, so that a commit from now on carries it)
    for run in runs:
        run_dir = study_dir / run.relative_dir
        if run_dir in finished:
            release_checkpoint(run_dir)
        elif (run_dir / "config.json").is_file() and not (run_dir / "done.json").is_file():
            carry_checkpoint(run_dir)
    jobs = [run_job(r, study_dir) for r in runs if study_dir / r.relative_dir not in finished]
    outcome.runs += len(runs)
    outcome.skipped += len(finished)
    failures = []
    bars = StudyProgress({study_dir / r.relative_dir: _steps_of(r) for r in runs}, finished=finished, desc=desc,
                         disable=not progress)
    with bars:
        if finished:
            log(f"{desc}: {len(finished)} of {counted(len(runs), 'run')} already finished, skipped")

        def on_finish(job: Job, result: dict | None, error: BaseException | None) -> None:
            if error is not None:
                failures.append(_failure_line(job, error))
                log(f"failed {failures[-1]}")
                return
            bars.finish(job.run_dir)
            outcome.trained += int(result["trained"])
            done = "trained" if result["trained"] else "already trained"
            evaluated = (f", evaluated {', '.join(result['evaluated'])} ({action_mode(runs[0].stochastic)})"
                         if result["evaluated"] else "")
            log(f"{job.label}: {done} ({result['env_steps']} env steps){evaluated}")

        backend.execute(jobs, on_finish)
    return failures


def select_hparams(trials: list[RunSpec], study_dir: Path) -> dict[tuple[str, str], tuple[float, float]]:
    """Per (environment, method), the trial with the highest mean validation-grid return (REFERENCE 2); ties go to
    the first in grid order. Writes hparams/selection.csv (every trial, `selected` marking the choice)."""
    rows = []
    for trial in trials:
        table = pd.read_csv(study_dir / trial.relative_dir / "eval" / "grid.csv")
        rows.append({"environment": trial.environment, "method": trial.method,
                     "gae_lambda": trial.config.agent.gae_lambda, "learning_rate": trial.config.agent.learning_rate,
                     "grid_mean": float(table["return"].mean()), "run": trial.relative_dir})
    frame = pd.DataFrame(rows)
    best = frame.groupby(["environment", "method"], sort=False)["grid_mean"].idxmax()
    frame["selected"] = False
    frame.loc[best.to_numpy(), "selected"] = True
    path = study_dir / "hparams" / "selection.csv"
    atomic_write_text(path, frame.to_csv(index=False))
    chosen = frame[frame["selected"]]
    return {(row.environment, row.method): (float(row.gae_lambda), float(row.learning_rate))
            for row in chosen.itertuples(index=False)}


def plan_swaps(study: StudySpec, runs: list[RunSpec]) -> list[SwapSpec]:
    """One swap matrix per environment and method of `study.swap_methods`, over that method's runs (its seeds)."""
    swaps = []
    for environment in (parse_environment(text).label for text in study.environments):
        for method in study.swap_methods:
            members = [r for r in runs if r.environment == environment and r.method == method]
            swaps.append(SwapSpec(environment, method, f"swap/{environment}/{parse_method(method).dir_name}",
                                  tuple(r.relative_dir for r in members), study.episodes, study.stochastic,
                                  study.eval_seed, members[0].config.physics_threads))
    return swaps


def _execute_swaps(backend: Backend, swaps: list[SwapSpec], study_dir: Path, outcome: StudyOutcome,
                   log) -> list[str]:
    jobs = [Job(s.label, run_swap, (s, str(study_dir)), cpus=s.num_threads) for s in swaps
            if not swap_is_current(s, study_dir / s.relative_dir)]
    failures = []

    def on_finish(job: Job, result: dict | None, error: BaseException | None) -> None:
        if error is not None:
            failures.append(_failure_line(job, error))
            log(f"failed {failures[-1]}")
            return
        outcome.swaps += int(result["computed"])
        log(f"{job.label}: swap matrix written ({action_mode(swaps[0].stochastic)})")

    backend.execute(jobs, on_finish)
    return failures


def _raise_if_failed(failures: list[str], study_dir: Path, phase: str, phases: str) -> None:
    """StudyFailed naming the failures of a phase: `phase` and `phases`, its job's noun in the singular and plural."""
    if failures:
        raise StudyFailed(f"{counted(len(failures), phase, phases)} failed in {study_dir}; fix the cause and re-run "
                          "the same command (finished runs are kept):\n" + "\n".join(failures))


def plan_adoptions(study: StudySpec, study_dir: Path, sources: list[str | os.PathLike]) -> list[tuple[Path, RunSpec]]:
    """(run directory, the study's run it is) for each run to adopt, checked before anything is written:
    UserError when one is not a run, is none of the study's runs (its config differs from each), or names a
    run that two sources or the study directory already hold otherwise (docs/STUDY_DIR.md, "Adopting runs")."""
    if not sources:
        return []
    if study.select_hparams:
        raise UserError("--adopt goes without --select-hparams: the study chooses those runs' hyper-parameters "
                        "first, so a run trained before cannot be known to be one of them")
    runs = plan_runs(study)
    adoptions, taken = [], {}
    for source in map(Path, sources):
        stored = read_json_object(source / "config.json")
        if stored is None:
            raise UserError(f"{source} is not a run directory (no readable config.json); give one that "
                            "`rap train` or a study wrote")
        differences = {run.label: config_differences(run, stored) for run in runs}
        match = next((run for run in runs if not differences[run.label]), None)
        if match is None:
            nearest = min(runs, key=lambda run: len(differences[run.label]))
            raise UserError(f"{source} is none of study {study.name}'s runs: nearest is {nearest.label}, whose "
                            f"config differs in {', '.join(differences[nearest.label])}; adopt a run trained with "
                            "the study's settings")
        if match.label in taken:
            raise UserError(f"{taken[match.label]} and {source} are both {match.label}; adopt one of them")
        taken[match.label] = source
        target = study_dir / match.relative_dir
        if target.exists() and any(target.iterdir()):
            raise UserError(f"{target} already holds {match.label}; remove it to adopt {source} there")
        adoptions.append((source, match))
    return adoptions


def adopt_runs(adoptions: list[tuple[Path, RunSpec]], study_dir: Path, log: Callable[[str], None]) -> None:
    """Copy each adopted run into its place in the study (a whole copy under a temporary name, then one rename:
    a killed adoption leaves no half run). The study then treats it as one of its own: it resumes it if it is
    unfinished, and evaluates it."""
    for source, run in adoptions:
        target = study_dir / run.relative_dir
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_name(f".{target.name}.adopting")
        shutil.rmtree(partial, ignore_errors=True)
        shutil.copytree(source, partial, ignore=shutil.ignore_patterns("*.lock", ".*.tmp"))
        if target.exists():  # empty (checked by plan_adoptions)
            target.rmdir()
        os.replace(partial, target)
        log(f"adopted {source} as {run.label}")


def run_study(study: StudySpec, out_dir: str | os.PathLike, *, backend: str = "local", address: str | None = None,
              workers: int | None = None, progress: bool = True, log: Callable[[str], None] | None = None,
              adopt: Sequence[str | os.PathLike] = ()) -> StudyOutcome:
    """Run `study` into `out_dir` on the chosen backend and write its report (DIR/report.md).

    Phases: hyper-parameter trials (with `select_hparams`), then the runs, then the swap matrices; each phase
    ends before the next starts, and a phase with failures stops the study with StudyFailed. `log` gets one line
    per finished job (default: printed above the progress bars). `adopt` names run directories trained before
    (by `rap train`, a ladder, another study) that are runs of this study: they are copied in, not retrained.
    """
    log = tqdm.write if log is None else log
    study_dir = Path(out_dir).resolve()
    if study_dir.exists() and not study_dir.is_dir():
        raise FileExistsError(f"{study_dir} exists and is not a directory; choose another --out")
    check_output_dir(study_dir)
    study_file = study_dir / STUDY_FILE
    # checked before the lock file is made, so that a refused study leaves no trace
    _check_study_dir(study, study_dir)
    adoptions = plan_adoptions(study, study_dir, list(adopt))
    # connect (or fail) before anything is written, so that bad backend options leave no directory behind
    runner = make_backend(backend, address=address, workers=workers, study_dir=str(study_dir))
    try:
        study_dir.mkdir(parents=True, exist_ok=True)
        with _study_lock(study_dir):
            changed = _check_study_dir(study, study_dir)
            if changed:  # other options than study.json's (evaluation, growth): say what they redo, then record them
                stored_runs = json.loads(study_file.read_text()).get("runs", [])
                for line in redo_lines(study, changed, stored_runs):
                    log(line)
            if changed is None or changed:
                _write_study_file(study, study_file)
            adopt_runs(adoptions, study_dir, log)
            outcome = StudyOutcome(study_dir)
            selection = None
            if study.select_hparams:
                trials = plan_hparam_trials(study)
                failures = _execute_runs(runner, trials, study_dir, outcome, desc="hparams", progress=progress,
                                         log=log)
                _raise_if_failed(failures, study_dir, "hyper-parameter trial", "hyper-parameter trials")
                selection = select_hparams(trials, study_dir)
                for (environment, method), (gae_lambda, learning_rate) in selection.items():
                    log(f"selected {environment} {method}: gae_lambda {gae_lambda:g}, learning rate "
                        f"{learning_rate:g}")
            runs = plan_runs(study, selection)
            failures = _execute_runs(runner, runs, study_dir, outcome, desc=study.name, progress=progress, log=log)
            _raise_if_failed(failures, study_dir, "run", "runs")
            failures = _execute_swaps(runner, plan_swaps(study, runs), study_dir, outcome, log)
            _raise_if_failed(failures, study_dir, "swap matrix", "swap matrices")
            outcome.report = build_report(study_dir)
            return outcome
    finally:
        runner.close()
