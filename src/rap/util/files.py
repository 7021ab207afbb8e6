"""Crash-safe files: everything rap writes goes to a temporary name in the same folder and is moved into place
with `os.replace`, which is atomic, so a process killed at any instant leaves the old file or the new one,
never a torn one."""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Sequence
from pathlib import Path

from rap.util.errors import UserError

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_group", "atomic_write_text", "check_output_dir"]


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
