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
