"""Progress bars that suit where they are shown.

On a terminal, `progress_bar` is a plain tqdm bar. Anywhere else (a log file, a pipe, CI, a notebook's
captured stderr) a redrawn bar would fill the output with carriage returns and cursor-movement escape codes, so
it prints a plain line instead: when it starts, then at most once every `LINE_INTERVAL_SECONDS` while it is
unfinished, and when it closes (so the finished bar is one line). Same arguments and methods as tqdm
(`update`, `set_postfix`, `close`, `n`, `total`, `tqdm.write`).
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

__all__ = ["LINE_INTERVAL_SECONDS", "LineProgress", "progress_bar"]

LINE_INTERVAL_SECONDS = 30.0


class LineProgress(tqdm):
    """A tqdm bar for output that is not a terminal: whole lines, rate-limited, no '\\r' and no escape codes."""

    def __init__(self, *args, line_interval: float = LINE_INTERVAL_SECONDS, **kwargs):
        self._line_interval = line_interval
        self._last_line: float | None = None
        self._closing = False
        kwargs.setdefault("ascii", True)
        kwargs.pop("dynamic_ncols", None)
        super().__init__(*args, **kwargs)

    def display(self, msg=None, pos=None):  # tqdm's hook for other front ends
        if msg is not None:  # tqdm clears or overwrites its line: nothing to clear in a log
            return False
        now = time.monotonic()
        # a finished bar is shown once, by its closing line (or not at all, with leave=False)
        finished = self.total is not None and self.n >= self.total
        if not self._closing and self._last_line is not None and (now - self._last_line < self._line_interval
                                                                  or finished):
            return True
        self._last_line = now
        # on close tqdm itself ends the line
        self.fp.write(self.__str__() + ("" if self._closing else "\n"))
        self.fp.flush()
        return True

    def clear(self, nolock=False):  # tqdm.write clears the bar before writing; a log keeps its lines
        pass

    def close(self):
        self._closing = True
        super().close()


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(*args, **kwargs) -> tqdm:
    """`tqdm(*args, **kwargs)` on a terminal, a `LineProgress` anywhere else (`file` defaults to stderr)."""
    stream = kwargs.get("file")
    stream = sys.stderr if stream is None else stream
    if kwargs.get("disable") or _is_terminal(stream):
        return tqdm(*args, **kwargs)
    return LineProgress(*args, **kwargs)
