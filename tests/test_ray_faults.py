"""Faults on a Ray cluster lose nothing (issue 24): a run whose worker dies mid-run is retried by Ray and resumes
from its last checkpoint, with every iteration in metrics.csv exactly once.

The cluster is a local multi-node one (`ray.cluster_utils.Cluster`: a head with no CPUs and worker nodes of 2 CPUs
each, all on 127.0.0.1 and one filesystem, REFERENCE 8), started and stopped by the test itself.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from rap.train.run import PAUSE_AFTER_ITERATION, read_metrics
from process_helpers import free_port

ITERATIONS = 6
STUDY = {"name": "fault", "environments": ["hopper"], "methods": ["ppo"], "seeds": [0],
         "total_steps": 4 * 16 * ITERATIONS, "suites": ["nominal"], "episodes": 1,
         "train_overrides": {"num_envs": 4, "rollout_len": 16, "physics_threads": 1, "checkpoint_every": 2}}
RUN = "runs/hopper/ppo/seed0"


def _parent(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _descendants(root: int) -> list[int]:
    """Live processes whose chain of parents reaches `root` (this test's own children and theirs), from /proc."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        pid = parent = int(entry)
        for _ in range(64):
            parent = _parent(parent)
            if parent in (None, 0, 1):
                break
            if parent == root:
                found.append(pid)
                break
    return found


def _state(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def _paused_worker(driver: subprocess.Popen, timeout: float = 600) -> int:
    """The pid of the Ray worker, one of this test's descendants, that stopped itself at the pause point."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if driver.poll() is not None:
            out, err = driver.communicate()
            raise AssertionError(f"the study ended (exit {driver.returncode}) before the pause: {out}{err[-3000:]}")
        for pid in _descendants(os.getpid()):
            try:
                title = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if title.startswith(b"ray::") and _state(pid) == "T":
                return pid
        time.sleep(0.2)
    raise AssertionError("no Ray worker reached the pause point")


@pytest.fixture
def cluster(monkeypatch):
    """A head node without CPUs (so that runs go to the worker nodes) in a short temp dir of its own; shut down,
    and its processes waited for, at the end."""
    cluster_utils = pytest.importorskip("ray.cluster_utils", reason="the Ray fault test needs ray (the dev extra)")
    monkeypatch.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # everything on 127.0.0.1 (REFERENCE 8)
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    # the cluster's sessions and its address file in a temp dir of its own, short (Ray's socket paths must fit
    # 107 bytes), never /tmp/ray
    temp_dir = tempfile.mkdtemp(prefix="rap-rayf-", dir="/tmp")
    os.mkdir(os.path.join(temp_dir, "ray"))
    monkeypatch.setenv("RAY_TMPDIR", temp_dir)
    # the head's minimal dashboard process takes port 8265 unless told another (REFERENCE 8)
    head = dict(num_cpus=0, node_ip_address="127.0.0.1", include_dashboard=False, dashboard_port=free_port())
    cluster = cluster_utils.Cluster(initialize_head=True, head_node_args=head, enable_token_auth=False)
    try:
        yield cluster
    finally:
        cluster.shutdown()
        deadline = time.monotonic() + 30
        while [p for p in _descendants(os.getpid()) if _state(p) not in (None, "Z")] and time.monotonic() < deadline:
            time.sleep(0.2)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_a_run_whose_ray_node_dies_mid_run_resumes_from_its_checkpoint(cluster, tmp_path):
    """Node A trains the run and its worker stops itself after iteration 3 (checkpoint at 2); node A then dies
    (raylet gone, the worker SIGKILLed, as a preempted machine), Ray retries the task on node B, and the run
    resumes from iteration 2: metrics.csv holds iterations 1-6 once each, its first two rows are the checkpoint's,
    and environment.json records the second session from iteration 2."""
    node_a = cluster.add_node(num_cpus=2, node_ip_address="127.0.0.1", env_vars={PAUSE_AFTER_ITERATION: "3"})
    study_file = tmp_path / "fault.json"
    study_file.write_text(json.dumps(STUDY))
    study_dir = tmp_path / "study"
    run_dir = study_dir / RUN
    environment = {key: value for key, value in os.environ.items() if key != PAUSE_AFTER_ITERATION}
    driver = subprocess.Popen([sys.executable, "-m", "rap.cli.main", "experiment", str(study_file), "--out",
                               str(study_dir), "--backend", "ray", "--address", cluster.address, "--quiet"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environment)
    try:
        worker = _paused_worker(driver)
        assert [row["iteration"] for row in read_metrics(run_dir)] == [1, 2, 3]
        assert json.loads((run_dir / "checkpoint.json").read_text())["iteration"] == 2
        before = (run_dir / "metrics.csv").read_text().splitlines()

        cluster.add_node(num_cpus=2, node_ip_address="127.0.0.1")  # node B, without the pause
        cluster.remove_node(node_a, allow_graceful=False)
        os.kill(worker, signal.SIGKILL)  # a stopped worker cannot see its raylet go; it holds the run's lock
        out, err = driver.communicate(timeout=600)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.communicate()
    assert driver.returncode == 0, err[-3000:]
    assert "(1 trained now, 0 already finished)" in out, out + err[-3000:]  # one run, over two sessions

    metrics = pd.read_csv(run_dir / "metrics.csv")
    assert metrics["iteration"].tolist() == list(range(1, ITERATIONS + 1))
    assert metrics["env_steps"].tolist() == [64 * i for i in range(1, ITERATIONS + 1)]
    # the header and the checkpoint's two rows, as the first session wrote them (timing columns too)
    assert (run_dir / "metrics.csv").read_text().splitlines()[:3] == before[:3]
    sessions = json.loads((run_dir / "environment.json").read_text())["sessions"]
    assert [session["from_iteration"] for session in sessions] == [0, 2], (sessions, err[-3000:])
    assert json.loads((run_dir / "done.json").read_text())["iterations"] == ITERATIONS
    assert (run_dir / "eval" / "nominal.json").is_file()
    assert not (run_dir / "checkpoint.npz").exists(), "a finished study run's checkpoint is released"
