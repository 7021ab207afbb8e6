"""The study's progress display: runs finished and env steps trained, as two tqdm bars.

Steps are read from the run directories themselves (the last line of each unfinished run's metrics.csv), by a
background thread, so the display works the same whether runs train in this process, in worker processes or on
Ray nodes that share the study directory.
"""

from __future__ import annotations

import threading
from pathlib import Path

from rap.experiments.runs import trained_steps
from rap.util.progress import progress_bar

__all__ = ["StudyProgress"]

POLL_SECONDS = 1.0


class StudyProgress:
    """Bars for `runs` (run directory -> total env steps); `finish(run_dir)` counts one run as done.

    Use as a context manager; `disable=True` draws nothing.
    """

    def __init__(self, runs: dict[Path, int], *, finished: set[Path], desc: str, disable: bool = False) -> None:
        self.totals = dict(runs)
        self.finished = set(finished)
        self.disable = disable
        self.runs_bar = progress_bar(total=len(runs), initial=len(self.finished), desc=f"{desc} runs", unit="run",
                                     position=0, dynamic_ncols=True, disable=disable)
        # a resumed study's bar starts at the steps already trained, so that tqdm's rate and time left count only
        # what this process trains (from 0 it would read the resumed steps as one burst of millions per second)
        self.steps_bar = progress_bar(total=sum(runs.values()), initial=self._steps_now(), desc=f"{desc} env steps",
                                      unit="step", unit_scale=True, position=1, dynamic_ncols=True, disable=disable)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="study-progress", daemon=True)

    def __enter__(self) -> StudyProgress:
        self._refresh_steps()
        if not self.disable:
            self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self._refresh_steps()
        self.steps_bar.close()
        self.runs_bar.close()

    def _steps_now(self) -> int:
        """Env steps trained so far over all runs: a finished run counts in full, an unfinished one to its metrics."""
        return sum(total if run_dir in self.finished else min(trained_steps(run_dir), total)
                   for run_dir, total in self.totals.items())

    def _refresh_steps(self) -> None:
        with self._lock:
            self.steps_bar.update(self._steps_now() - self.steps_bar.n)

    def _poll(self) -> None:
        while not self._stop.wait(POLL_SECONDS):
            self._refresh_steps()

    def finish(self, run_dir: Path) -> None:
        with self._lock:
            if run_dir not in self.finished:
                self.finished.add(run_dir)
                self.runs_bar.update(1)
        self._refresh_steps()
