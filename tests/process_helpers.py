"""Process helpers shared by the kill-and-resume tests (tests/test_train.py, tests/test_experiments.py,
tests/test_ray_faults.py)."""

import os
import socket
import subprocess
import time


def wait_until_stopped(process: subprocess.Popen, timeout: float = 300) -> None:
    """Block until `process` has stopped itself (the RAP_TEST_PAUSE_AFTER_ITERATION hook, docs/RUN_DIR.md)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pid, status = os.waitpid(process.pid, os.WNOHANG | os.WUNTRACED)
        if pid:
            assert os.WIFSTOPPED(status), f"the process ended (status {status}) instead of pausing"
            return
        time.sleep(0.05)  # polling a state that, once reached, stays: no race
    process.kill()
    raise AssertionError("the process did not reach its pause point")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (for a test's Ray cluster)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]
