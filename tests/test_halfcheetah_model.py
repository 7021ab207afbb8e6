"""HalfCheetah's model without MuJoCo 4's deprecated `settotalmass`: the same model bit for bit, no warning, and no
MUJOCO_LOG.TXT left in the working directory."""

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from rap.envs.robots import ROBOTS

STATISTICS = ("meaninertia", "meanmass", "meansize", "extent", "center")


def differing_fields(model, reference):
    differ = []
    for name in dir(reference):
        if name.startswith("_"):
            continue
        try:
            ours, theirs = getattr(model, name), getattr(reference, name)
        except Exception:  # properties that need more than a model
            continue
        if isinstance(theirs, np.ndarray) and not np.array_equal(ours, theirs, equal_nan=True):
            differ.append(name)
    differ += [f"stat.{k}" for k in STATISTICS
               if not np.array_equal(np.asarray(getattr(model.stat, k)), np.asarray(getattr(reference.stat, k)))]
    return differ


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_model_is_gymnasiums_bit_for_bit(robot, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # compiling HalfCheetah's asset as Gymnasium does logs its warning here
    spec = ROBOTS[robot]
    assert differing_fields(spec.load_model(), mujoco.MjModel.from_xml_path(spec.xml_path)) == []


def test_a_halfcheetah_run_writes_no_mujoco_log_and_prints_no_warning(tmp_path):
    code = ("from rap.sim.run import simulate_random; "
            "print(simulate_random('halfcheetah', num_envs=2, steps=3, num_threads=1))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "halfcheetah: 6 env steps" in result.stdout
    output = (result.stdout + result.stderr).lower()
    assert "settotalmass" not in output and "deprecated" not in output and "warning" not in output
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
