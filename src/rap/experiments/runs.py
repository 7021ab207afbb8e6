"""One run of a study, start to finish: `run_one(spec, run_dir)` trains (or resumes) and evaluates it.

Both backends call exactly this function, locally or inside a Ray task, so the same seeds give the same files
wherever they ran. It is idempotent: a finished run (done.json and every suite's result files with the study's
evaluation options) is left untouched; an unfinished one continues from its last checkpoint (rap.train.run);
an evaluation that is missing, or was made with other options, is (re)done.

A per-run lock file beside the run directory (`.seed0.lock`) keeps two processes from working on one run at
once; the operating system drops it when its holder dies, so a killed study leaves no stale lock.

A study outlives the machine it started on (DESIGN decision 10, docs/STUDY_DIR.md): while a run is unfinished,
its own `.gitignore` (CARRY_FILE) takes its checkpoint back out of the repository's ignore rules, so that a plain
`git add` of the study commits it and a clone resumes the run exactly where the checkpoint left it. Once the run
is trained and evaluated, `release_checkpoint` deletes the checkpoint and that file, and the user's next commit
drops them: the repository only ever holds the checkpoints of runs in flight.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from rap.eval.runner import plan_suite, run_plan
from rap.envs.robots import get_robot
from rap.envs.uncertainty import load_set
from rap.eval.suites import SuiteOptions, get_suite, split_suite_spec
from rap.eval.swap import swap_matrix, write_swap_result
from rap.eval.tables import write_suite_result
from rap.eval.targets import load_run, policy_digests
from rap.experiments.spec import RunSpec
from rap.train.config import LEARNERS, PPOConfig, TrainConfig
from rap.train.run import resume_run, start_run
from rap.util.errors import UserError
from rap.util.files import atomic_write_text, file_lock
from rap.util.names import ENV_STEPS

__all__ = ["CARRY_FILE", "SWAP_RUNS_FILE", "SwapSpec", "carry_checkpoint", "config_differences", "eval_is_current",
           "release_checkpoint", "run_is_finished", "run_lock", "run_one", "run_swap", "swap_is_current",
           "trained_steps"]

def _scalar_defaults(cls) -> dict:
    """A config dataclass's fields with a plain default, as config.json holds them."""
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING
            and isinstance(f.default, (bool, int, float, str, type(None)))}


_CONFIG_DEFAULTS = _scalar_defaults(TrainConfig)
_PPO_DEFAULTS = _scalar_defaults(PPOConfig)  # a learner's fields, `agent.min_std` say
LOCK_WAIT_SECONDS = 60.0  # a killed study's workers may take a moment to die and drop their locks
SWAP_RUNS_FILE = "runs.json"  # written last into a swap folder: which runs it covers, with which options
# an unfinished study run's own git rules: keep its checkpoint (which /results/**/checkpoint.* in the repository's
# .gitignore leaves out) and never its half-written temporaries (rap.util.files); docs/STUDY_DIR.md
CARRY_FILE = ".gitignore"
CARRIED = ("checkpoint.npz", "checkpoint.json")
CARRY_TEXT = ("# written by rap: this study run is unfinished, so git keeps its checkpoint and a clone of the\n"
              "# repository resumes it; rap deletes the checkpoint and this file once the run is trained and\n"
              "# evaluated, and the next commit drops them (docs/STUDY_DIR.md, carrying a study to another machine)\n"
              + "".join(f"!/{name}\n" for name in CARRIED) + ".*.tmp\n")


@contextlib.contextmanager
def run_lock(run_dir: Path, wait_seconds: float = LOCK_WAIT_SECONDS):
    """Hold an exclusive lock on `run_dir` (a `.NAME.lock` file beside it, deleted when released) for the block."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    path = run_dir.parent / f".{run_dir.name}.lock"

    def busy() -> UserError:
        return UserError(f"run {run_dir} is locked by another process ({path}); wait for the other `rap "
                         "experiment` to finish or stop it")

    with file_lock(path, wait_seconds, busy):
        yield


def read_json_object(path: Path) -> dict | None:
    """The JSON object in `path`, or None when the file is missing, unreadable, not JSON or not an object: a
    study's own records are re-made, not trusted, when damaged."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def suite_options(spec: RunSpec, suite: str) -> tuple[str, SuiteOptions]:
    """A study suite entry's registered name and the options its evaluation of this run uses."""
    name, argument = split_suite_spec(suite)
    uncertainty_set = argument if name == "uncertainty" else None
    attack_adversary = (argument or "action") if name == "attack" else "action"
    # the run's own thread budget for evaluation and for any attacker trained, so that a Ray task stays within
    # the CPUs it asked for
    options = SuiteOptions(episodes=spec.episodes_for(suite), friction_range=spec.config.friction_range,
                           stochastic=spec.stochastic, seed=spec.eval_seed, attack_steps=spec.attack_steps,
                           attack_seeds=spec.attack_seeds, attack_adversary=attack_adversary,
                           physics_threads=spec.config.physics_threads, uncertainty_set=uncertainty_set,
                           points=spec.points_for(suite), progress=False)
    return name, options


def result_stem(spec: RunSpec, suite: str) -> str:
    """The stem of a suite entry's result files in `eval/` (`grid`, `uncertainty_m2td3-2d`)."""
    name, options = suite_options(spec, suite)
    registered = get_suite(name)
    if registered.file_stem is None:
        return name
    return registered.file_stem(get_robot(spec.config.robot), options)


def eval_is_current(spec: RunSpec, run_dir: Path, suite: str) -> bool:
    """Whether the suite's eval/<stem>.csv and .json exist and were made with this study's evaluation options."""
    stem = result_stem(spec, suite)
    summary = read_json_object(run_dir / "eval" / f"{stem}.json")
    if summary is None or not (run_dir / "eval" / f"{stem}.csv").is_file():
        return False
    name, options = suite_options(spec, suite)
    wanted = {"episodes_per_setting": spec.episodes_for(suite), "stochastic": spec.stochastic,
              "seed": spec.eval_seed, "friction_range_name": spec.config.friction_range}
    if name == "attack":
        wanted.update(attack_steps=spec.attack_steps, attack_seeds=spec.attack_seeds)
        if options.attack_adversary != "action":  # an action attack's file has no such key
            wanted["attack_adversary"] = options.attack_adversary
    if name == "uncertainty":  # the same set, point for point
        wanted["uncertainty_set"] = load_set(options.uncertainty_set, spec.config.robot).with_coverage(
            options.points).describe()
    if "policies" in summary:  # files from before rap recorded the policies were measured on the same agent
        wanted["policies"] = policy_digests(run_dir)
    return all(summary.get(key) == value for key, value in wanted.items())


def carry_checkpoint(run_dir: Path) -> None:
    """Mark an unfinished run so that git keeps its checkpoint: its CARRY_FILE (a `.gitignore` of its own)."""
    path = run_dir / CARRY_FILE
    try:
        if path.read_text() == CARRY_TEXT:
            return
    except OSError:
        pass
    atomic_write_text(path, CARRY_TEXT)


def release_checkpoint(run_dir: Path) -> bool:
    """Delete a finished run's carried checkpoint, then its CARRY_FILE (so that a crash in between leaves the mark,
    and the next study run finishes the job); whether anything was deleted. A run without the mark (trained before
    studies carried checkpoints) keeps its checkpoint, which the repository's .gitignore leaves out."""
    path = run_dir / CARRY_FILE
    try:
        if path.read_text() != CARRY_TEXT:
            return False
    except OSError:
        return False
    for name in CARRIED:
        (run_dir / name).unlink(missing_ok=True)
    path.unlink()
    return True


def run_is_finished(spec: RunSpec, run_dir: Path) -> bool:
    """Trained (done.json) and every suite evaluated with the study's options: nothing left to do."""
    return (run_dir / "done.json").is_file() and all(eval_is_current(spec, run_dir, s) for s in spec.suites)


def trained_steps(run_dir: Path) -> int:
    """Env steps a run has trained so far, read from the last complete line of its metrics.csv (0 if none)."""
    done = read_json_object(run_dir / "done.json")
    if done is not None:
        return int(done.get("env_steps", 0))
    try:
        lines = (run_dir / "metrics.csv").read_text().splitlines()
    except OSError:
        return 0
    if len(lines) < 2:
        return 0
    header = lines[0].split(",")
    for line in reversed(lines[1:]):  # the last line may be half-written while the run appends it
        values = line.split(",")
        if len(values) == len(header):
            try:
                return int(float(values[header.index(ENV_STEPS)]))
            except (ValueError, IndexError):
                continue
    return 0


def config_differences(spec: RunSpec, stored: dict) -> list[str]:
    """The config fields in which a run's config.json (`stored`) differs from `spec`'s: none when it is the run
    the spec would train."""
    wanted = json.loads(spec.config.to_json())
    # a field added since the run was made reads as its default there (a new option's default leaves training as
    # it was): at the top level (dr_friction_range, say) and in each learner's PPO config (agent.min_std)
    stored = {**_CONFIG_DEFAULTS, **stored}
    for learner in LEARNERS:
        if isinstance(stored.get(learner), dict):
            stored[learner] = {**_PPO_DEFAULTS, **stored[learner]}
    # the record of named settings says how the config was made, not what it is: the fields themselves compare
    stored.pop("settings", None)
    wanted.pop("settings", None)
    if stored.get("num_adversaries") == wanted.get("num_adversaries") == 0:
        # a run without adversaries builds no adversary learner (rap.train.loop.Trainer): its adversary config
        # shapes nothing, so a preset whose adversary default changed (issue 23) still names the same training
        stored.pop("adversary", None)
        wanted.pop("adversary", None)
    return sorted(k for k in set(stored) | set(wanted) if stored.get(k) != wanted.get(k))


def _check_config(spec: RunSpec, run_dir: Path) -> None:
    """ValueError if the run directory holds a run of another config (the code's defaults changed, say)."""
    stored = read_json_object(run_dir / "config.json")
    if stored is None:
        raise UserError(f"{run_dir} exists but its config.json is missing or damaged; remove the directory to "
                        "retrain that run")
    differing = config_differences(spec, stored)
    if differing:
        raise UserError(f"{run_dir} holds a run with another config ({', '.join(differing)} differ); remove it "
                        "to retrain, or use another --out")


def run_one(spec: RunSpec, run_dir: str | os.PathLike) -> dict:
    """Train (or resume) and evaluate one run; returns what was done: {run, trained, evaluated, env_steps}.

    Everything is in `run_dir` (docs/RUN_DIR.md); evaluation results go to `run_dir/eval/<suite>.csv|json`.
    While it trains, its checkpoint is marked for git (`carry_checkpoint`); once trained and evaluated, the
    checkpoint is deleted (`release_checkpoint`): docs/STUDY_DIR.md.
    """
    run_dir = Path(run_dir)
    with run_lock(run_dir):
        trained = False
        if not run_dir.exists() or not any(run_dir.iterdir()):
            start_run(spec.config, run_dir, progress=False, before_training=carry_checkpoint)
            trained = True
        else:
            _check_config(spec, run_dir)
            if not (run_dir / "done.json").is_file():
                carry_checkpoint(run_dir)  # a run started before studies carried checkpoints gets its mark here
                resume_run(run_dir, progress=False)
                trained = True
        evaluated = []
        pending = [suite for suite in spec.suites if not eval_is_current(spec, run_dir, suite)]
        if pending:
            target = load_run(str(run_dir))
            for suite in pending:
                name, options = suite_options(spec, suite)
                result = run_plan(plan_suite(target, name, options), num_threads=spec.config.physics_threads,
                                  progress=False)
                write_suite_result(result, str(run_dir / "eval"))
                evaluated.append(suite)
        release_checkpoint(run_dir)  # trained and evaluated: nothing will resume it (docs/STUDY_DIR.md)
        return {"run": spec.label, "trained": trained, "evaluated": evaluated, "env_steps": trained_steps(run_dir)}


# ------------------------------------------------------------------------------------------------ swaps
@dataclass(frozen=True)
class SwapSpec:
    """A swap matrix of one (environment, method) across its seeds (REFERENCE 5), written to `relative_dir`.

    `run_dirs` are relative to the study directory; `episodes` per adversary, `stochastic` and `seed` are the
    study's evaluation options; `num_threads` the physics threads it may use.
    """

    environment: str
    method: str
    relative_dir: str
    run_dirs: tuple[str, ...]
    episodes: int
    stochastic: bool
    seed: int
    num_threads: int

    @property
    def label(self) -> str:
        return self.relative_dir

    def record(self) -> dict:
        """The content of runs.json: what the matrix covers (the report reads it to name the matrix)."""
        return {"environment": self.environment, "method": self.method, "runs": list(self.run_dirs),
                "episodes": self.episodes, "stochastic": self.stochastic, "seed": self.seed}


def swap_is_current(spec: SwapSpec, out_dir: Path) -> bool:
    record = read_json_object(out_dir / SWAP_RUNS_FILE)
    if isinstance(record, dict):
        record = {key: value for key, value in record.items() if key != "timing"}  # a cost, not what it covers
    return record == spec.record() and (out_dir / "swap.csv").is_file()


def run_swap(spec: SwapSpec, study_dir: str | os.PathLike) -> dict:
    """Compute and write one swap matrix (swap.csv, swap_long.csv, swap.png, README.md, runs.json last)."""
    study_dir = Path(study_dir)
    out_dir = study_dir / spec.relative_dir
    if swap_is_current(spec, out_dir):
        return {"swap": spec.label, "computed": False}
    started = time.perf_counter()
    result = swap_matrix([str(study_dir / d) for d in spec.run_dirs], episodes=spec.episodes,
                         stochastic=spec.stochastic, seed=spec.seed, num_threads=spec.num_threads, progress=False)
    write_swap_result(result, str(out_dir))
    # what the matrix cost, as a suite's JSON records it (benchmarks/study_cost.py)
    timing = {"timing": {"wall_seconds": round(time.perf_counter() - started, 3)}}
    atomic_write_text(out_dir / SWAP_RUNS_FILE, json.dumps({**spec.record(), **timing}, indent=2))
    return {"swap": spec.label, "computed": True}
