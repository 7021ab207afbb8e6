"""rap.util: atomic files keep the old content on failure, leave no temporary files, and get ordinary modes."""

import os
import stat

import pytest

from rap.util.files import atomic_write, atomic_write_text


def test_atomic_write_replaces_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "sub" / "table.csv"
    atomic_write_text(path, "a\n")
    atomic_write_text(path, "b\n")
    assert path.read_text() == "b\n"
    assert sorted(p.name for p in path.parent.iterdir()) == ["table.csv"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "report.md"
    atomic_write_text(path, "old\n")

    def write(tmp):
        with open(tmp, "w") as handle:
            handle.write("half")
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError):
        atomic_write(path, write)
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_written_files_follow_the_umask_not_mkstemps_0600(tmp_path, umask):
    previous = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "f.json", "{}")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "f.json").stat().st_mode) == 0o666 & ~umask


# ------------------------------------------------------------------------------------------- file_lock
def test_a_file_lock_excludes_a_second_holder_and_leaves_no_file(tmp_path):
    import threading
    import time as clock

    from rap.util.files import file_lock

    path = tmp_path / ".study.lock"
    events = []

    def busy():
        return RuntimeError("busy")

    with file_lock(path, 0, busy):
        assert path.is_file()
        with pytest.raises(RuntimeError, match="busy"), file_lock(path, 0, busy):
            pass  # a second holder is refused at once
        assert path.is_file()  # and the refused one deletes nothing

        def waiter():
            with file_lock(path, 5, busy):
                events.append(("waiter holds", path.is_file()))

        thread = threading.Thread(target=waiter)
        thread.start()
        clock.sleep(0.5)  # the waiter opened the file and waits on it; the holder deletes it on release
        events.append(("holder releases", None))
    thread.join(10)
    assert events == [("holder releases", None), ("waiter holds", True)]
    assert not path.exists()


def test_a_file_lock_whose_file_was_replaced_while_waiting_locks_the_new_file(tmp_path, monkeypatch):
    """The waiter locked the file its holder deleted; a third process made a new one meanwhile: the waiter
    must not think it holds the lock (the third may hold the new file), so it locks the new file instead."""
    import fcntl
    import os

    from rap.util import files

    path = tmp_path / ".seed0.lock"
    calls = []
    real_flock = fcntl.flock

    def flock(handle, operation):
        calls.append(os.fstat(handle.fileno()).st_ino)
        real_flock(handle, operation)
        if len(calls) == 1:  # right after the first lock: the file is deleted and made anew under the waiter
            os.unlink(path)
            path.write_text("")

    monkeypatch.setattr(files.fcntl, "flock", flock)
    with files.file_lock(path, 1, RuntimeError):
        held = os.stat(path).st_ino
    assert len(calls) == 2 and calls[1] == held != calls[0]
    assert not path.exists()
