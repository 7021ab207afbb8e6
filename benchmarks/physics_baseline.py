"""The physics-only limit every throughput benchmark compares with, measured in the same process.

`time_rollout` steps N copies of a robot with `mujoco.rollout` (MuJoCo's thread pool, `skip_checks=True`,
preallocated outputs), one agent step (frame_skip substeps) per call, feeding the final state back: no
observation, reward, policy or learning, only the physics of the same batch on the same threads.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from mujoco import rollout

from rap.envs.robots import ROBOTS, nominal_model


def time_rollout(robot: str, num_envs: int, threads: int, steps: int) -> float:
    spec = ROBOTS[robot]
    model = nominal_model(robot)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(model, full)
    state0 = np.empty(nstate)
    mujoco.mj_getState(model, data, state0, full)
    state = np.tile(state0, (num_envs, 1))
    models = [model] * num_envs
    datas = [mujoco.MjData(model) for _ in range(threads)]
    out = np.empty((num_envs, spec.frame_skip, nstate))
    sensors = np.empty((num_envs, spec.frame_skip, model.nsensordata))
    rng = np.random.default_rng(0)
    controls = rng.uniform(-1, 1, size=(steps, num_envs, 1, model.nu)).repeat(spec.frame_skip, axis=2)
    with rollout.Rollout(nthread=threads) as pool:
        start = time.perf_counter()
        for t in range(steps):
            pool.rollout(models, datas, state, controls[t], skip_checks=True, nstep=spec.frame_skip,
                         state=out, sensordata=sensors)
            state[:] = out[:, -1]
        elapsed = time.perf_counter() - start
    return num_envs * steps / elapsed


class StealMeter:
    """The share of CPU time the hypervisor gave other guests (`steal` in /proc/stat) while a block ran.

    On a shared virtual machine a burst of steal slows physics on both threads far more than a one-thread
    update, so a ratio whose two rates met different steal is not a measurement of the code; the benchmarks print
    this beside each figure. `fraction` is None where /proc/stat is missing (not Linux).

        with StealMeter() as steal:
            ...
        steal.fraction  # e.g. 0.02
    """

    def __enter__(self) -> StealMeter:
        self._start = _cpu_jiffies()
        self.fraction: float | None = None
        return self

    def __exit__(self, *exc) -> None:
        end = _cpu_jiffies()
        if self._start is not None and end is not None:
            total = sum(end) - sum(self._start)
            self.fraction = (end[7] - self._start[7]) / total if total > 0 else 0.0


def _cpu_jiffies() -> list[int] | None:
    """The machine's cumulative CPU times (user, nice, system, idle, iowait, irq, softirq, steal, ...)."""
    try:
        with open("/proc/stat") as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    return [int(value) for value in fields[1:]] if fields[:1] == ["cpu"] and len(fields) > 8 else None


def steal_text(fraction: float | None) -> str:
    return "steal n/a" if fraction is None else f"steal {100 * fraction:.0f}%"
