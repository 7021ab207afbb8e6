"""A study outlives the machine it started on (DESIGN decision 10, docs/STUDY_DIR.md): an interrupted study is
committed with a plain `git add`, cloned, and finished in the clone exactly as it finishes where it started; a
finished run's checkpoint leaves the repository."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rap.experiments.backends import Backend
from rap.experiments.runs import CARRY_FILE, CARRY_TEXT, carry_checkpoint, release_checkpoint
from rap.experiments.spec import StudySpec, plan_runs
from rap.experiments.study import StudyOutcome, _execute_runs
from rap.train.config import make_config
from rap.train.run import PAUSE_AFTER_ITERATION, load_checkpoint, resume_run
from rap.util.errors import UserError
from rap.util.names import CHECKPOINT_FORMAT
from rap.util.names import TIMING_COLUMNS
from process_helpers import wait_until_stopped

ROOT = Path(__file__).resolve().parents[1]
TIMING = TIMING_COLUMNS
ITERATIONS = 6
STUDY = {"name": "tiny", "environments": ["hopper"], "methods": ["ppo"], "seeds": [0, 1],
         "total_steps": 4 * 16 * ITERATIONS, "suites": ["nominal"], "episodes": 2,
         "train_overrides": {"num_envs": 4, "rollout_len": 16, "physics_threads": 1, "checkpoint_every": 2}}
RUNS = ["runs/hopper/ppo/seed0", "runs/hopper/ppo/seed1"]
# git without the machine's own configuration, so that a user's settings cannot change what is ignored
GIT_ENV = {**os.environ, "GIT_CONFIG_NOSYSTEM": "1", "GIT_CONFIG_GLOBAL": os.devnull,
           "GIT_AUTHOR_NAME": "rap test", "GIT_AUTHOR_EMAIL": "rap-test@example.invalid",
           "GIT_COMMITTER_NAME": "rap test", "GIT_COMMITTER_EMAIL": "rap-test@example.invalid"}

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="needs the git command")


def git(repo: Path, *args: str) -> str:
    result = subprocess.run(["git", *args], cwd=repo, env=GIT_ENV, capture_output=True, text=True, check=True)
    return result.stdout


def new_repository(path: Path) -> Path:
    """A git repository with this project's .gitignore, as a user's checkout of rap has."""
    path.mkdir()
    git(path, "init", "-q")
    shutil.copy(ROOT / ".gitignore", path / ".gitignore")
    return path


def experiment(repo: Path, env: dict | None = None, **popen) -> subprocess.Popen:
    """`rap experiment results/tiny.json --out results/tiny` in `repo`, as a user runs it there."""
    environment = {key: value for key, value in os.environ.items() if key != PAUSE_AFTER_ITERATION}
    return subprocess.Popen([sys.executable, "-m", "rap.cli.main", "experiment", "results/tiny.json", "--out",
                             "results/tiny", "--quiet"], cwd=repo, env={**environment, **(env or {})}, **popen)


def finish(repo: Path) -> str:
    process = experiment(repo, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    return stdout


# ------------------------------------------------------------------------------------------------ marks
@needs_git
def test_an_unfinished_runs_mark_keeps_its_checkpoint_in_git_and_a_finished_one_lets_it_go(tmp_path):
    repo = new_repository(tmp_path / "repo")
    run_dir = repo / "results" / "study" / "runs" / "hopper" / "ppo" / "seed0"
    run_dir.mkdir(parents=True)
    for name in ("checkpoint.npz", "checkpoint.json", "metrics.csv", ".checkpoint.npz.0123456789ab.tmp"):
        (run_dir / name).write_bytes(b"x")
    git(repo, "add", "results")
    assert sorted(Path(p).name for p in git(repo, "ls-files", "results").split()) == ["metrics.csv"]

    carry_checkpoint(run_dir)
    carry_checkpoint(run_dir)  # idempotent
    assert (run_dir / CARRY_FILE).read_text() == CARRY_TEXT
    git(repo, "add", "results")
    assert sorted(Path(p).name for p in git(repo, "ls-files", "results").split()) == [
        ".gitignore", "checkpoint.json", "checkpoint.npz", "metrics.csv"], "the temporary must stay out"
    git(repo, "commit", "-q", "-m", "in flight")

    assert release_checkpoint(run_dir) and not release_checkpoint(run_dir)
    assert sorted(p.name for p in run_dir.iterdir()) == [".checkpoint.npz.0123456789ab.tmp", "metrics.csv"]
    git(repo, "add", "results")  # the user's next commit drops them
    assert sorted(Path(p).name for p in git(repo, "ls-files", "results").split()) == ["metrics.csv"]


def test_a_run_without_the_mark_keeps_its_checkpoint(tmp_path):
    """A run trained before studies carried checkpoints, or a `.gitignore` the user wrote: left alone."""
    (tmp_path / "checkpoint.npz").write_bytes(b"x")
    assert not release_checkpoint(tmp_path) and (tmp_path / "checkpoint.npz").exists()
    (tmp_path / CARRY_FILE).write_text("*.png\n")
    assert not release_checkpoint(tmp_path) and (tmp_path / "checkpoint.npz").exists()
    assert (tmp_path / CARRY_FILE).read_text() == "*.png\n"


class NoBackend(Backend):
    """Runs nothing: what a study does before its jobs start is all that is looked at."""

    def execute(self, jobs, on_finish) -> None:
        self.jobs = jobs


def test_a_study_marks_its_unfinished_runs_before_any_job_starts(tmp_path):
    """Runs left unfinished by a rap from before the marks are marked at once, so that a commit carries them; a
    finished run's leftover mark goes, with its checkpoint."""
    runs = plan_runs(StudySpec(**STUDY))
    unfinished, finished = (tmp_path / run.relative_dir for run in runs)
    for run_dir in (unfinished, finished):
        run_dir.mkdir(parents=True)
        (run_dir / "config.json").write_text(runs[0].config.to_json())
        (run_dir / "checkpoint.npz").write_bytes(b"x")
    carry_checkpoint(finished)
    (finished / "done.json").write_text(json.dumps({"iterations": ITERATIONS}))
    (finished / "eval").mkdir()
    (finished / "eval" / "nominal.csv").write_text("return\n1\n")
    (finished / "eval" / "nominal.json").write_text(json.dumps(
        {"episodes_per_setting": 2, "stochastic": True, "seed": 0, "friction_range_name": None}))
    backend = NoBackend()
    _execute_runs(backend, runs, tmp_path, StudyOutcome(tmp_path), desc="tiny", progress=False, log=lambda line: None)
    assert [job.run_dir for job in backend.jobs] == [unfinished]
    assert (unfinished / CARRY_FILE).read_text() == CARRY_TEXT and (unfinished / "checkpoint.npz").exists()
    assert not (finished / CARRY_FILE).exists() and not (finished / "checkpoint.npz").exists()


def test_a_checkpoint_written_before_compression_still_loads(tmp_path):
    """Checkpoints are deflated, their JSON in UTF-8 bytes; one with an uncompressed numpy-string JSON loads too."""
    meta = {"format": CHECKPOINT_FORMAT, "iteration": 3}
    np.savez(tmp_path / "checkpoint.npz", weights=np.arange(4.0), meta=np.array(json.dumps(meta)))
    state = load_checkpoint(tmp_path)
    assert state["meta"] == meta and state["weights"].tolist() == [0.0, 1.0, 2.0, 3.0]


def test_a_finished_run_whose_checkpoint_a_study_deleted_says_so(tmp_path):
    config = make_config("hopper", total_steps=64, num_envs=4, rollout_len=16, physics_threads=1)
    (tmp_path / "config.json").write_text(config.to_json())
    (tmp_path / "metrics.csv").write_text("iteration,env_steps\n1,64\n")
    (tmp_path / "done.json").write_text(json.dumps({"iterations": 1, "env_steps": 64, "wall_seconds": 1.0}))
    with pytest.raises(UserError, match="is missing and the run is finished .a study deletes"):
        resume_run(tmp_path, progress=False, total_steps=128)


# ------------------------------------------------------------------------------------------ two machines
@pytest.mark.slow
@needs_git
def test_an_interrupted_study_finishes_in_a_fresh_clone_as_it_does_in_place(tmp_path):
    home = new_repository(tmp_path / "home")
    (home / "results").mkdir()
    (home / "results" / "tiny.json").write_text(json.dumps(STUDY))
    # seed0 trains and is evaluated, then seed1 stops after its iteration 3 (checkpoint at 2): the machine goes
    process = experiment(home, {PAUSE_AFTER_ITERATION: f"3:{RUNS[1]}"}, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    wait_until_stopped(process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    study = home / "results" / "tiny"
    assert load_checkpoint(study / RUNS[1])["meta"]["iteration"] == 2
    assert len(pd.read_csv(study / RUNS[1] / "metrics.csv")) == 3 and not (study / RUNS[1] / "done.json").exists()

    git(home, "add", "results")  # what a user runs (docs/STUDY_DIR.md)
    git(home, "commit", "-q", "-m", "the study so far")
    tracked = set(git(home, "ls-files", "results/tiny").split())
    carried = {f"results/tiny/{RUNS[1]}/{name}" for name in ("checkpoint.npz", "checkpoint.json", CARRY_FILE)}
    assert carried <= tracked, "the unfinished run's checkpoint must be committed"
    assert not any("checkpoint" in path for path in tracked - carried), "a finished run's checkpoint was committed"
    assert not any(path.endswith((".lock", ".tmp")) or "/tensorboard/" in path for path in tracked), tracked
    git(tmp_path, "clone", "-q", str(home), "away")
    away = tmp_path / "away"

    assert "2 runs (1 trained now, 1 already finished)" in finish(away)
    assert "2 runs (1 trained now, 1 already finished)" in finish(home)
    for run in RUNS:
        there, here = away / "results" / "tiny" / run, study / run
        assert (there / "agent.onnx").read_bytes() == (here / "agent.onnx").read_bytes(), run
        metrics_there, metrics_here = pd.read_csv(there / "metrics.csv"), pd.read_csv(here / "metrics.csv")
        assert metrics_there["iteration"].tolist() == list(range(1, ITERATIONS + 1))
        columns = [c for c in metrics_here.columns if c not in TIMING and not c.endswith("_seconds")]
        pd.testing.assert_frame_equal(metrics_there[columns], metrics_here[columns])
        pd.testing.assert_frame_equal(pd.read_csv(there / "eval" / "nominal.csv"),
                                      pd.read_csv(here / "eval" / "nominal.csv"))
        for name in ("checkpoint.npz", "checkpoint.json", CARRY_FILE):
            assert not (there / name).exists() and not (here / name).exists(), f"{run}/{name} is left"

    # the next commit drops the finished run's checkpoint: `git status` shows it deleted, `git add` removes it
    status = git(away, "status", "--porcelain", "results/tiny").splitlines()
    assert {f" D {path}" for path in carried} <= set(status), status
    git(away, "add", "results")
    tracked = git(away, "ls-files", "results/tiny").split()
    assert not any("checkpoint" in path or path.endswith(CARRY_FILE) for path in tracked), tracked
    assert "results/tiny/report.md" in tracked
