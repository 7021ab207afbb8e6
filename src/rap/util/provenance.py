"""What a run trained with: package versions and the machine, one record per training session.

A run's numbers are only comparable with another's on the same software and hardware: the same seed gives the
same `metrics.csv` on the same machine (tests/test_train.py), and speed columns vary with the CPU. So each time
`rap train` starts or resumes a run it appends one session to the run directory's `environment.json`
(docs/RUN_DIR.md).
"""

from __future__ import annotations

import json
import os
import platform
import time
from importlib import metadata
from pathlib import Path

from rap.util.files import atomic_write_text

__all__ = ["ENVIRONMENT_FILE", "PACKAGES", "record_session", "session_record"]

ENVIRONMENT_FILE = "environment.json"
# the distributions whose versions decide a run's numbers: the simulator, the learning core, the env definitions
PACKAGES = ("rap-rl", "mujoco", "jax", "jaxlib", "optax", "numpy", "gymnasium", "onnx", "onnxruntime")


def _cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what `platform` says."""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def session_record(from_iteration: int) -> dict:
    """One training session: when it started, after which iteration, the package versions (None where a package
    is not installed), Python, the OS and the CPU."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)
    return {
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "from_iteration": from_iteration,
        "packages": {name: _version(name) for name in PACKAGES},
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpus_available": len(cpus),
    }


def record_session(run_dir: Path, from_iteration: int) -> None:
    """Append this session to `run_dir/environment.json` (atomically). An unreadable file is started afresh
    rather than failing a run over its provenance."""
    path = Path(run_dir) / ENVIRONMENT_FILE
    try:
        sessions = json.loads(path.read_text())["sessions"]
        if not isinstance(sessions, list):
            sessions = []
    except (OSError, ValueError, KeyError, TypeError):
        sessions = []
    sessions.append(session_record(from_iteration))
    atomic_write_text(path, json.dumps({"sessions": sessions}, indent=2))
