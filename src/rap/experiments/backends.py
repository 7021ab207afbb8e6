"""Where a study's runs execute: one interface, a local runner and a Ray runner (DESIGN decision 7).

A `Job` is one call of a module-level function (`run_one` for a run, `run_swap` for a swap matrix) with its
arguments and the CPUs it uses. `LocalBackend` calls jobs one after another in this process, or K at a time in
spawned worker processes; it never imports Ray. `RayBackend` connects to an existing cluster
(`ray.init(address=...)`) and submits every job as a Ray task that asks for the job's CPUs; the run directories
must lie on a filesystem that every node of the cluster mounts (one machine, or a shared disk), which each task
checks before it starts.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing
import os
import signal
import socket
import sys
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from rap.util.errors import UserError
from rap.util.interrupts import Interrupted, StopSignals, note, sigterm_as_keyboard_interrupt, signal_name

__all__ = ["BACKENDS", "Backend", "Job", "LocalBackend", "RayBackend", "make_backend"]

BACKENDS = ("local", "ray")
CONNECT_TIMEOUT_SECONDS = 5.0  # ray.init retries an unreachable address for minutes; a plain TCP probe does not
# a Ray task whose worker or node dies is run again, this many times at most; a run resumes from its last checkpoint,
# so the retry continues it (tests/test_ray_faults.py). A job that raises is not retried: it would raise again.
TASK_RETRIES = 3


@dataclass(frozen=True)
class Job:
    """One unit of work: `function(*args)` returning a dict; `cpus` it keeps busy; `label` for messages;
    `run_dir` for a training run (its progress is read from there), None for other jobs."""

    label: str
    function: Callable[..., dict]
    args: tuple
    cpus: int
    run_dir: Path | None = None


# called with (job, result or None, exception or None) as each job ends
OnFinish = Callable[[Job, dict | None, BaseException | None], None]


class Backend(ABC):
    """Runs jobs and reports each as it ends; a failed job does not stop the others."""

    @abstractmethod
    def execute(self, jobs: list[Job], on_finish: OnFinish) -> None: ...

    def close(self) -> None:
        """Release workers or the cluster connection."""


def _start_worker(parent_pid: int) -> None:
    """Worker initializer. On Linux, have the kernel kill this worker when the study process dies (a SIGKILLed
    `rap experiment` must not leave workers training behind it); elsewhere the per-run locks still keep a re-run
    from touching a run that an orphan is working on. A worker ignores SIGINT (a terminal's Ctrl-C reaches every
    process of its group): the study process decides, and stops its workers with SIGTERM (`_stop_workers`), on
    which a worker ends itself: at once when idle or evaluating (every file it writes is atomic), after saving when
    training (the run's own handler holds SIGTERM off for that, rap.train.run, and `_work` ends the process)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _end_worker)
    # tqdm's own lock would be a multiprocessing semaphore, which a worker ended by os._exit leaves for the resource
    # tracker to report as leaked; a spawned worker shares no lock with another process, so a thread lock is the same
    tqdm.set_lock(threading.RLock())
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:  # the parent died before the request above took effect
        os._exit(1)


def _end_worker(signum: int, frame=None) -> None:
    """A worker's way out on a stop: the process ends here, whatever its pool expects. A worker that went back
    to its pool instead would wait there for work that never comes once the pool has seen another worker die
    (ProcessPoolExecutor then marks itself broken and joins its workers), and the study would hang."""
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    os._exit(128 + signum)


def _work(function: Callable, *args):
    """A job in a worker: a run that a SIGTERM stopped after saving itself ends the worker (`_end_worker`)."""
    try:
        return function(*args)
    except Interrupted as interrupted:
        _end_worker(interrupted.signum)


def _study_interrupted(signum: int, where: str) -> Interrupted:
    return Interrupted(f"interrupted by {signal_name(signum)}: {where}; re-run the same `rap experiment` command to "
                       "continue the study (its finished runs are kept)", signum)


class LocalBackend(Backend):
    """Jobs on this machine: in this process one after another (`workers=1`), or `workers` at a time in
    spawned processes (spawn, not fork: XLA and MuJoCo thread pools do not survive a fork).

    SIGINT or SIGTERM stops the study once the runs in training have saved themselves (docs/RUN_DIR.md,
    "Interrupting a run"): in this process the run does it and raises `Interrupted`; with workers, the study
    process sends each worker SIGTERM, waits for them, and raises `Interrupted` itself.
    """

    def __init__(self, workers: int = 1) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise UserError(f"--workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def execute(self, jobs: list[Job], on_finish: OnFinish) -> None:
        if self.workers == 1:
            for job in jobs:
                try:
                    result = job.function(*job.args)
                except Interrupted as interrupted:  # the run saved itself: the study stops with it
                    raise _study_interrupted(interrupted.signum, interrupted.summary) from None
                except Exception as error:  # reported with the job's name; the other jobs go on
                    on_finish(job, None, error)
                else:
                    on_finish(job, result, None)
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_start_worker, initargs=(os.getpid(),))
        pending = {self._pool.submit(_work, job.function, *job.args): job for job in jobs}
        try:
            with sigterm_as_keyboard_interrupt():
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        job = pending.pop(future)
                        error = future.exception()
                        on_finish(job, None if error is not None else future.result(), error)
        except KeyboardInterrupt as interrupt:
            self._stop_workers(getattr(interrupt, "signum", signal.SIGINT))

    def _stop_workers(self, signum: int) -> None:
        """SIGTERM to every worker, then wait for each to end: a worker that trains finishes its iteration, saves the
        run and ends, an idle or evaluating one ends at once (`_start_worker`). The pool is shut down only after
        that, so that nothing waits on its protocol with workers gone. Signals meanwhile are only noted: the study
        process going would take its workers with it mid-save."""
        note(f"rap: {signal_name(signum)}: the study stops once its runs in training have saved themselves")
        with StopSignals("still stopping: waiting for the runs in training to save themselves"):
            workers = multiprocessing.active_children()
            for worker in workers:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(worker.pid, signal.SIGTERM)
            for worker in workers:
                worker.join()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        raise _study_interrupted(signum, "the runs in training are saved at their last iteration")

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _probe(address: str) -> None:
    """ValueError unless something listens at HOST:PORT (ray.init itself would retry for minutes)."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise UserError(f"Ray address {address!r} is not HOST:PORT; give the head node's address, e.g. "
                        "--address 127.0.0.1:6379")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_SECONDS):
            pass
    except OSError as error:
        reason = error.strerror or type(error).__name__
        # Ray 2.61's `ray start --head` refuses to start without an auth token (REFERENCE 8), so the hint gives one
        raise UserError(f"no Ray cluster answers at {address} ({reason}); start one on that machine with `export "
                        "RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))') && ray start "
                        f"--head --port {port}` and run rap with the same RAY_AUTH_TOKEN (docs/STUDY_DIR.md, \"A Ray "
                        "cluster\"), or give the right --address") from None


def _ray_call(job: Job, study_dir: str) -> dict:
    """A job inside a Ray task, after checking that this node sees the study directory."""
    if not os.path.isfile(os.path.join(study_dir, "study.json")):
        raise FileNotFoundError(f"the Ray worker on {socket.gethostname()} cannot see {study_dir}/study.json: the "
                                "Ray backend needs the study directory on a filesystem every node mounts")
    return job.function(*job.args)


class RayBackend(Backend):
    """Jobs as Ray tasks on the existing cluster at `address`, each asking for `job.cpus` CPUs.

    Ray re-runs a task whose worker or node died (`TASK_RETRIES` times at most), on any node with the CPUs; since
    a run resumes from its last checkpoint, the retry continues the run instead of repeating it, and the dead
    worker's run lock went with its process.
    """

    def __init__(self, address: str, study_dir: str) -> None:
        if address != "auto":
            _probe(address)
        try:
            import ray
        except ImportError:
            raise UserError("the Ray backend needs the ray package: pip install 'ray>=2.9' (or the project's "
                            "ray extra), or use --backend local") from None
        self._ray = ray
        self.study_dir = study_dir
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, ValueError) as error:
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            hint = " (set RAY_AUTH_TOKEN to the cluster's token, REFERENCE 8)" if "token" in first_line.lower() else ""
            raise UserError(f"cannot connect to the Ray cluster at {address}: {first_line}{hint}") from None
        self._remote = ray.remote(_ray_call)

    def execute(self, jobs: list[Job], on_finish: OnFinish) -> None:
        ray = self._ray
        if not jobs:
            return
        cluster_cpus = ray.cluster_resources().get("CPU", 0)
        largest = max(job.cpus for job in jobs)
        if largest > cluster_cpus:
            raise UserError(f"a job asks for {largest} CPUs but the Ray cluster has {cluster_cpus:g} in all; lower "
                            "physics_threads (train_overrides) or add nodes")
        pending = {self._remote.options(num_cpus=job.cpus, name=job.label, max_retries=TASK_RETRIES,
                                        retry_exceptions=False).remote(job, self.study_dir): job
                   for job in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as error:
                    # a task's own exception arrives wrapped; report the original one
                    on_finish(job, None, getattr(error, "cause", None) or error)
                else:
                    on_finish(job, result, None)

    def close(self) -> None:
        self._ray.shutdown()


def make_backend(name: str, *, address: str | None, workers: int | None, study_dir: str) -> Backend:
    """The backend called `name`, with its options checked (before anything is written)."""
    if name not in BACKENDS:
        raise UserError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "local":
        if address is not None:
            raise UserError("--address is for --backend ray; the local backend runs on this machine")
        return LocalBackend(1 if workers is None else workers)
    if workers is not None:
        raise UserError("--workers is for the local backend; on Ray each run asks for its CPUs and the cluster "
                        "runs as many at once as it has CPUs for")
    if address is None:
        raise UserError("--backend ray needs --address HOST:PORT of a running cluster (docs/STUDY_DIR.md, \"A Ray "
                        "cluster\", starts one)")
    return RayBackend(address, study_dir)
