"""Ctrl-C and SIGTERM keep a run's work (docs/RUN_DIR.md, "Interrupting a run"): the iteration in progress
finishes, its checkpoint, policies and metrics are saved together, the run says where it is and how to resume,
and `rap train --resume` continues from there; a second signal during that save changes nothing."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import rap.train.run as run_module
from process_helpers import wait_until_stopped
from rap.eval import SuiteOptions, load_run, run_suite
from rap.train.loop import Trainer
from rap.train.run import load_checkpoint, read_metrics, resume_run, start_run
from test_train import tiny_config

SAMPLES = 4 * 16  # env steps per iteration of the tiny runs


def rap_cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "rap.cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=300, **kwargs)


def assert_saved_at(run_dir: Path, iteration: int) -> None:
    """The run holds iteration `iteration` whole: its checkpoint, its policies and exactly its metrics rows."""
    assert load_checkpoint(run_dir)["meta"]["iteration"] == iteration
    assert json.loads((run_dir / "checkpoint.json").read_text())["iteration"] == iteration
    assert json.loads((run_dir / "policy.json").read_text())["env_steps"] == iteration * SAMPLES
    assert (run_dir / "agent.onnx").is_file()
    assert [row["iteration"] for row in read_metrics(run_dir)] == list(range(1, iteration + 1))
    assert not (run_dir / "done.json").exists()
    assert not list(run_dir.glob(".*.tmp")), "a temporary file was left behind"


def signal_in_iteration(monkeypatch, iteration: int, signum: int = signal.SIGINT) -> None:
    """The process sends itself `signum` as iteration `iteration` starts (a Ctrl-C in the middle of it)."""
    iterate = Trainer.iterate

    def iterate_and_signal(trainer):
        if trainer.iteration + 1 == iteration:
            os.kill(os.getpid(), signum)
        return iterate(trainer)

    monkeypatch.setattr(Trainer, "iterate", iterate_and_signal)


# ------------------------------------------------------------------------------------------ the Python API
def test_the_api_saves_the_iteration_a_ctrl_c_came_in_and_raises_keyboard_interrupt(tmp_path, monkeypatch):
    """Before the first periodic checkpoint (every 20 of 5 iterations): iteration 2 is finished and saved."""
    run_dir = tmp_path / "run"
    signal_in_iteration(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt) as raised:
        start_run(tiny_config(total_steps=SAMPLES * 5, checkpoint_every=20), run_dir,
                  progress=False)
    message = str(raised.value)
    assert "SIGINT" in message and "iteration 2 of 5" in message and f"rap train --resume {run_dir}" in message
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler, "the handler must be put back"
    assert_saved_at(run_dir, 2)
    target = load_run(run_dir)  # an evaluable run
    assert len(run_suite(target, "nominal", SuiteOptions(episodes=1), progress=False).episodes) == 1
    monkeypatch.undo()
    resume_run(run_dir, progress=False)
    assert [row["iteration"] for row in read_metrics(run_dir)] == [1, 2, 3, 4, 5]
    assert json.loads((run_dir / "done.json").read_text())["iterations"] == 5


def test_a_second_signal_during_the_save_leaves_the_new_checkpoint_whole(tmp_path, monkeypatch):
    """Two more signals arrive while the interrupted run saves, after its checkpoint and before its policies (the
    point where an interrupted save would leave the policies of another iteration than the checkpoint's): the
    save goes on, and the run holds iteration 3 whole."""
    run_dir = tmp_path / "run"
    signal_in_iteration(monkeypatch, 3)
    export = run_module.export_policies
    signalled = []

    def export_under_fire(trainer, directory):
        if not signalled:  # the save of the interrupted iteration: its checkpoint is written already
            assert load_checkpoint(directory)["meta"]["iteration"] == 3
            signalled.append(True)
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
        export(trainer, directory)

    monkeypatch.setattr(run_module, "export_policies", export_under_fire)
    with pytest.raises(KeyboardInterrupt) as raised:
        start_run(tiny_config(total_steps=SAMPLES * 6, checkpoint_every=4), run_dir,
                  progress=False)
    assert signalled and "iteration 3 of 6" in str(raised.value)
    assert_saved_at(run_dir, 3)


# ------------------------------------------------------------------------------------------ the command line
TRAIN = ["train", "--env", "hopper", "--num-adversaries", "1", "--num-envs", 4, "--rollout-len", 16,
         "--physics-threads", 1]


def interrupted_train(run_dir: Path, *, iterations: int, checkpoint_every: int, pause_after: int,
                      signum: int) -> subprocess.CompletedProcess:
    """`rap train`, stopped after iteration `pause_after` (RAP_TEST_PAUSE_AFTER_ITERATION), sent `signum` there and
    let go on: the signal lands between iterations `pause_after` and `pause_after + 1`, as a Ctrl-C at a known
    point."""
    args = [*TRAIN, "--total-steps", SAMPLES * iterations, "--checkpoint-every", checkpoint_every, "--out", run_dir]
    process = subprocess.Popen([sys.executable, "-m", "rap.cli.main", *map(str, args)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "RAP_TEST_PAUSE_AFTER_ITERATION": str(pause_after)})
    wait_until_stopped(process)
    process.send_signal(signum)
    process.send_signal(signal.SIGCONT)
    stdout, stderr = process.communicate(timeout=300)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def assert_resumes_after(run_dir: Path, iteration: int, iterations: int) -> None:
    resumed = rap_cli("train", "--resume", run_dir)
    assert resumed.returncode == 0, resumed.stderr
    assert f"continuing after iteration {iteration}\n" in resumed.stdout, resumed.stdout
    assert [row["iteration"] for row in read_metrics(run_dir)] == list(range(1, iterations + 1))
    assert json.loads((run_dir / "done.json").read_text())["iterations"] == iterations


@pytest.mark.slow
def test_ctrl_c_of_rap_train_before_its_first_checkpoint_keeps_an_evaluable_run(tmp_path):
    run_dir = tmp_path / "run"
    result = interrupted_train(run_dir, iterations=5, checkpoint_every=20, pause_after=1, signum=signal.SIGINT)
    assert result.returncode == 130, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last == (f"rap: interrupted by SIGINT: {run_dir} is saved at iteration 1 of 5 (64 env steps: checkpoint, "
                    f"policies and metrics); continue it with `rap train --resume {run_dir}`"), last
    assert "Aborted!" not in result.stderr and "Traceback" not in result.stderr
    assert_saved_at(run_dir, 1)
    evaluated = rap_cli("eval", run_dir, "--suite", "nominal", "--episodes", 1, "--quiet")
    assert evaluated.returncode == 0, evaluated.stderr
    assert (run_dir / "eval" / "nominal.json").is_file()
    assert_resumes_after(run_dir, 1, 5)


@pytest.mark.slow
def test_sigterm_between_two_checkpoints_saves_the_last_iteration_not_the_last_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    result = interrupted_train(run_dir, iterations=6, checkpoint_every=2, pause_after=3, signum=signal.SIGTERM)
    assert result.returncode == 143, result.stderr
    assert "interrupted by SIGTERM" in result.stderr and "iteration 3 of 6 (192 env steps" in result.stderr
    assert_saved_at(run_dir, 3)
    assert_resumes_after(run_dir, 3, 6)


# ------------------------------------------------------------------------------------------------- studies
STUDY = {"name": "tiny", "environments": ["hopper"], "methods": ["ppo"], "seeds": [0, 1], "total_steps": SAMPLES * 6,
         "suites": ["nominal"], "swap_methods": [], "episodes": 1,
         "train_overrides": {"num_envs": 4, "rollout_len": 16, "physics_threads": 1, "checkpoint_every": 4}}


@pytest.mark.slow
def test_ctrl_c_of_a_study_saves_its_run_in_training_and_a_rerun_finishes_it(tmp_path):
    study_file = tmp_path / "tiny.json"
    study_file.write_text(json.dumps(STUDY))
    study_dir = tmp_path / "study"
    seed1 = study_dir / "runs/hopper/ppo/seed1"
    # the runs train one after another in this process; seed1 stops after its iteration 3 (checkpoints every 4)
    process = subprocess.Popen([sys.executable, "-m", "rap.cli.main", "experiment", str(study_file), "--out",
                                str(study_dir), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "RAP_TEST_PAUSE_AFTER_ITERATION": "3:runs/hopper/ppo/seed1"})
    wait_until_stopped(process)
    process.send_signal(signal.SIGINT)
    process.send_signal(signal.SIGCONT)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 130, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith(f"rap: interrupted by SIGINT: {seed1} is saved at iteration 3 of 6") and \
        last.endswith("re-run the same `rap experiment` command to continue the study "
                      "(its finished runs are kept)"), last
    assert_saved_at(seed1, 3)
    assert (seed1 / ".gitignore").is_file(), "an unfinished run keeps its checkpoint marked for git"
    result = rap_cli("experiment", study_file, "--out", study_dir, "--quiet")
    assert result.returncode == 0, result.stderr
    assert "2 runs (1 trained now, 1 already finished)" in result.stdout
    assert [row["iteration"] for row in read_metrics(seed1)] == list(range(1, 7))


def _children(pid: int) -> dict[int, str]:
    """{pid: state letter} of every process whose parent is `pid`, read from /proc."""
    children = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # gone meanwhile
            if int(fields[1]) == pid:
                children[int(entry.name)] = fields[0]
    return children


def stopped_descendant(pid: int, timeout: float = 300) -> int:
    """The pid of a process below `pid` that has stopped itself (a study's worker at its pause point)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for child, state in _children(pid).items():
            if state == "T":
                return child
        time.sleep(0.1)
    raise AssertionError("no worker reached its pause point")


def paused_study_with_workers(tmp_path: Path) -> tuple[subprocess.Popen, Path, Path, int]:
    """`rap experiment` of STUDY with 2 workers in a session of its own, seed1's worker paused after its iteration
    3: (the study process, the study file, the study directory, the paused worker's pid)."""
    study_file = tmp_path / "tiny.json"
    study_file.write_text(json.dumps(STUDY))
    study_dir = tmp_path / "study"
    process = subprocess.Popen([sys.executable, "-m", "rap.cli.main", "experiment", str(study_file), "--out",
                                str(study_dir), "--workers", "2", "--quiet"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True,
                               env={**os.environ, "RAP_TEST_PAUSE_AFTER_ITERATION": "3:runs/hopper/ppo/seed1"})
    return process, study_file, study_dir, stopped_descendant(process.pid)


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_of_a_study_with_workers_leaves_every_run_consistent(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group; the study process stops its two workers with SIGTERM
    and waits for them. Whichever iteration each run got to, it holds that iteration whole, and a re-run finishes
    the study."""
    process, study_file, study_dir, worker = paused_study_with_workers(tmp_path)
    os.killpg(process.pid, signal.SIGINT)
    os.kill(worker, signal.SIGCONT)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 130, stderr
    assert "re-run the same `rap experiment` command" in stderr.strip().splitlines()[-1], stderr
    for seed in ("seed0", "seed1"):
        run_dir = study_dir / "runs/hopper/ppo" / seed
        if (run_dir / "done.json").exists():  # trained before the signal (its evaluation may have been cut)
            continue
        state = load_checkpoint(run_dir)
        if state is None:  # stopped before its first iteration ended: nothing to keep, and nothing claims to be
            assert seed == "seed0" and not (run_dir / "policy.json").exists()
            continue
        assert_saved_at(run_dir, state["meta"]["iteration"])
    result = rap_cli("experiment", study_file, "--out", study_dir, "--workers", "2", "--quiet")
    assert result.returncode == 0, result.stderr
    for seed in ("seed0", "seed1"):
        assert [row["iteration"] for row in read_metrics(study_dir / "runs/hopper/ppo" / seed)] == list(range(1, 7))


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_of_a_study_with_an_idle_worker_does_not_hang(tmp_path):
    """The case that hung (CI, 18 Dec): one worker idle (seed0 trained and evaluated, no job left for it), the other
    paused in seed1's training. The idle worker ends on SIGTERM at once; a pool that sees a worker die marks itself
    broken, terminates the others and joins them, and a training worker that went back to the pool after saving
    waited there for work for ever. Each worker now ends itself (experiments/backends.py, `_end_worker`)."""
    process, study_file, study_dir, worker = paused_study_with_workers(tmp_path)
    evaluated = study_dir / "runs/hopper/ppo/seed0/eval/nominal.json"
    deadline = time.monotonic() + 300
    while not evaluated.is_file() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert evaluated.is_file(), "seed0 was not evaluated"
    time.sleep(1.0)  # its worker hands the result back and waits for work that will not come
    workers = {pid for pid in _children(process.pid)  # the pool's workers, not multiprocessing's resource tracker
               if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()}
    os.killpg(process.pid, signal.SIGINT)
    time.sleep(1.0)  # the idle worker is gone before the paused one goes on
    os.kill(worker, signal.SIGCONT)
    try:
        _, stderr = process.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        raise AssertionError("the study did not stop") from None
    assert process.returncode == 130, stderr
    assert_saved_at(study_dir / "runs/hopper/ppo/seed1", 3)
    assert worker in workers and len(workers) == 2, workers
    assert not [pid for pid in workers if Path(f"/proc/{pid}").exists()], "a worker outlived the study"
    result = rap_cli("experiment", study_file, "--out", study_dir, "--workers", "2", "--quiet")
    assert result.returncode == 0, result.stderr
    assert "2 runs (1 trained now, 1 already finished)" in result.stdout

