"""Ctrl-C and SIGTERM as a request to stop cleanly (docs/RUN_DIR.md, "Interrupting a run").

`StopSignals` turns SIGINT and SIGTERM into a flag for the block it guards: the work in progress (a training
iteration, then its save) is not cut short; the code inside polls `stop.signum` at a point where stopping is
safe. A second signal while the flag is set only prints a note, so it cannot tear a save in half; SIGKILL still
stops the process at once. A signal the process ignores (SIG_IGN, e.g. a job started with `nohup`) stays ignored,
and outside the main thread (where Python cannot install handlers) the block guards nothing.

`Interrupted` is what such work raises once it has saved itself: a KeyboardInterrupt, so that `except Exception`
does not swallow it, with the signal's number and a message that says where the work stopped and how to go on.
The `rap` command prints the message in one line and exits 128 + the signal's number (130 for SIGINT, 143 for
SIGTERM), as a shell does for a process a signal ended.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

__all__ = ["STOP_SIGNALS", "Interrupted", "StopSignals", "note", "sigterm_as_keyboard_interrupt", "signal_name"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(KeyboardInterrupt):
    """Work stopped by a signal after saving itself. `str()` is the whole message; `summary` a short form (where
    it stopped) for a caller that says the rest itself; `exit_code` is 128 + `signum`."""

    def __init__(self, message: str, signum: int, summary: str | None = None):
        super().__init__(message, signum, summary)  # all in args, so that it pickles (a study's worker processes)

    @property
    def message(self) -> str:
        return self.args[0]

    @property
    def signum(self) -> int:
        return self.args[1]

    @property
    def summary(self) -> str:
        return self.args[2] or self.args[0]

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    def __str__(self) -> str:
        return self.message


def note(text: str) -> None:
    """One line on the process's stderr, written with one os.write: safe inside a signal handler, where the main
    thread may be halfway through writing to sys.stderr itself."""
    try:
        os.write(sys.__stderr__.fileno() if sys.__stderr__ is not None else 2, (text + "\n").encode())
    except (OSError, ValueError):
        pass


class StopSignals:
    """`with StopSignals(first_note) as stop:` SIGINT and SIGTERM set `stop.signum` (the first one's number) and
    print `first_note` (once) instead of interrupting; the previous handlers come back at the end of the block."""

    def __init__(self, first_note: str, again_note: str = "still stopping: the work in progress is being saved; "
                                                          "it ends once that is done"):
        self.signum: int | None = None
        self._notes = (first_note, again_note)
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                if signal.getsignal(signum) is not signal.SIG_IGN:
                    self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            # None: a handler not installed from Python; the default is the closest to it
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        self._previous.clear()

    def _handle(self, signum: int, frame) -> None:
        again = self.signum is not None
        if not again:
            self.signum = signum
        note(f"rap: {signal_name(signum)}{' again' if again else ''}: {self._notes[again]}")


@contextlib.contextmanager
def sigterm_as_keyboard_interrupt():
    """In the block, SIGTERM raises KeyboardInterrupt in the main thread as SIGINT does (its `signum` attribute
    says which it was), so that one `except KeyboardInterrupt` handles both; nothing changes outside the main
    thread, or where SIGTERM already has a handler or is ignored."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handle(signum, frame):
        error = KeyboardInterrupt()
        error.signum = signum
        raise error

    signal.signal(signal.SIGTERM, handle)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
