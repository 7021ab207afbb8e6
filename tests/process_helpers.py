"""Process helpers shared by the kill-and-resume tests (tests/test_train.py, tests/test_experiments.py)."""

import os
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
