"""Crash-safe files: everything rap writes goes to a temporary name in the same folder and is moved into place
with `os.replace`, which is atomic, so a process killed at any instant leaves the old file or the new one,
never a torn one. And `file_lock`, the lock files of studies and runs, which leave nothing behind."""

from __future__ import annotations

import contextlib
import fcntl
import os
import secrets
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from rap.util.errors import UserError

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_group", "atomic_write_text", "check_output_dir",
           "file_lock"]

LOCK_POLL_SECONDS = 0.2


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> None:
    """Call `write(tmp_path)` to produce the file, then move it onto `path` (creating the folder)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = _create_temporary(directory, os.path.basename(path))
    try:
        write(tmp)
        with open(tmp, "rb+") as handle:  # on disk before the rename makes it visible
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _create_temporary(directory: str, name: str) -> str:
    """A new empty file `.<name>.<random>.tmp` in `directory`. Unlike mkstemp's owner-only 0600, it is created
    with mode 0666, so the kernel applies the umask and the final file gets the mode an ordinary open() gives."""
    while True:
        tmp = os.path.join(directory, f".{name}.{secrets.token_hex(6)}.tmp")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:  # a 48-bit name already taken: draw again
            continue


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "wb") as handle:
            handle.write(data)
    atomic_write(path, write)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_group(files: Sequence[tuple[str | os.PathLike, bytes]]) -> list[str]:
    """Write files that belong together (a table and its summary) so that no crash leaves a mixed set.

    Every file's new content is written to a temporary and flushed before any file is replaced, so an error
    while producing them changes nothing. The last file is the group's commit mark: its old version is removed
    before the others are replaced, and its new one is moved into place last. A process killed in between
    leaves the others each whole (old or new) and the mark absent, which readers take as "not written".
    Returns the paths, in order.
    """
    paths = [os.fspath(path) for path, _ in files]
    temps: list[str] = []
    try:
        for path, (_, data) in zip(paths, files):
            directory = os.path.dirname(os.path.abspath(path))
            os.makedirs(directory, exist_ok=True)
            tmp = _create_temporary(directory, os.path.basename(path))
            temps.append(tmp)
            with open(tmp, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
        if paths and os.path.exists(paths[-1]):
            os.remove(paths[-1])
        for tmp, path in zip(temps, paths):
            os.replace(tmp, path)
    finally:
        for tmp in temps:
            if os.path.exists(tmp):
                os.remove(tmp)
    return paths


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> None:
    """UserError unless `path` is a folder or can be made one: neither it nor the nearest of its parents that
    exists may be a file. Called before any work starts, so that the results have somewhere to go."""
    path = Path(path)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        where = "is a file" if existing == path else f"cannot be created: {existing} is a file"
        raise UserError(f"{option} {path} {where}, not a folder; choose another {option}")


@contextlib.contextmanager
def file_lock(path: str | os.PathLike, wait_seconds: float, busy: Callable[[], Exception]) -> Iterator[None]:
    """Hold an exclusive `flock` on the file `path` for the block: created if missing, deleted on release, so
    that a finished study leaves no lock files. Raises `busy()` when another process holds it for longer than
    `wait_seconds` (0: do not wait). The lock dies with its process.

    Deleting a lock file is safe because a process that opened it before it was deleted checks, once it holds
    the lock, that `path` still names the file it locked (the same inode); if not (deleted, or made anew), it
    lets go and locks the file that `path` names now. The holder deletes the file before it unlocks."""
    path = os.fspath(path)
    deadline = time.monotonic() + wait_seconds
    while True:
        handle = open(path, "a+")
        try:
            while True:
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        raise busy() from None
                    time.sleep(LOCK_POLL_SECONDS)
            try:
                current = os.stat(path).st_ino == os.fstat(handle.fileno()).st_ino
            except FileNotFoundError:
                current = False
        except BaseException:
            handle.close()
            raise
        if current:
            break
        handle.close()  # locked a file its holder deleted meanwhile: try the one `path` names now
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        handle.close()  # closing the last descriptor releases the flock
