"""Physics backends: N copies of one MuJoCo model, stepped together in C.

Two backends share one small interface, because no single MuJoCo entry point is both exact and complete here:

- `BatchPhysics` uses MuJoCo's own batch stepper, `mujoco.batch.Batch`. Its state rows carry the constraint
  solver's warm start (`qacc_warmstart`), so it is bit-identical to one `MjData` per env stepped with `mj_step`
  (REFERENCE 7: `mujoco.rollout` zeroes the warm start, and HalfCheetah and Ant then drift from Gymnasium), and
  per-env dynamics are per-simulation model fields (`Batch.expand`). It is the default and the fastest.
- `ThreadedPhysics` keeps one `MjModel`/`MjData` per env and steps them from a thread pool with
  `mujoco.mj_step` (which releases the GIL), followed by `mj_rnePostConstraint`. Gymnasium's Ant-v5 reward reads
  `cfrc_ext` computed by that call after the step, which `mujoco.batch` does not compute; so robots whose reward
  uses contact forces (Ant) run here. It can also copy further MjData arrays after each step (`fields`:
  Humanoid-v5's observation reads cinert, cvel, qfrc_actuator and cfrc_ext, its reward xipos). It is also the
  reference the batch backend is tested against.

Arrays named `qpos`, `qvel` are `[N, nq]`, `[N, nv]` float64 and always describe the current state.

Both backends' `step` take optional external forces, `forces` `[N, K, 6]` on the bodies `bodies` `[K]` (rows of
MjData's `xfrc_applied`: force xyz, torque xyz, world frame). They are in `xfrc_applied` for every substep of
that call (and, on the threaded backend, for the `mj_rnePostConstraint` after it, as in a Gymnasium env whose
`xfrc_applied` is set before its step) and are zeroed when the call returns, so a later step, or a reset, never
sees them. Without `forces`, `xfrc_applied` is never touched.
"""

from __future__ import annotations

import copy
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
from mujoco.batch import Batch

from rap.util.errors import UserError

__all__ = ["BatchPhysics", "ThreadedPhysics", "make_physics"]


class BatchPhysics:
    """N simulations on `mujoco.batch.Batch` with per-simulation geom friction and body mass."""

    needs_post_constraint = False

    def __init__(self, model: mujoco.MjModel, num_envs: int, num_threads: int, track_body: int | None = None):
        self.model = model
        self.num_envs = num_envs
        self._batch = Batch(model, nsim=num_envs, nthread=num_threads)
        self.qpos = self._batch.bind("qpos")
        self.qvel = self._batch.bind("qvel")
        self._ctrl = self._batch.bind("ctrl")
        self._xpos = self._batch.bind("xpos") if track_body is not None else None
        self._track_body = track_body
        self._xfrc = None  # the state rows' xfrc_applied `[N, nbody, 6]`, bound at the first step with forces
        self._xmat = None  # every body's orientation `[N, nbody, 9]`, bound at the first `body_up` (posture)
        # per-simulation copies of the model fields dynamics settings change (DESIGN decision 4): the paper's
        # two from the start, any other (rap.envs.dynamics.DYNAMICS_FIELDS) when a setting first writes it
        self._expanded = {name: self._batch.expand(name) for name in ("geom_friction", "body_mass")}
        self._batch.reset()
        # every simulation's state row as mj_resetData leaves it (the model's defaults: qpos0, zero velocities,
        # warm start, controls and applied forces, time 0); `reset` copies rows of it instead of calling the C
        # reset, which costs about 110 us a simulation on a cold cache (a figure from de71a53 that no committed
        # measurement records), most of a rollout's reset time (docs/research/speed-history.md, "The paper
        # preset's remaining overheads": a paper iteration's resets took 0.60 s, 0.034-0.040 s with the copied
        # rows). None of the fields a dynamics setting writes (DYNAMICS_FIELDS) enters those defaults, so one
        # copy serves every setting.
        self._state = self._batch.state
        self._reset_rows = self._state.copy()

    def step(self, ctrl: np.ndarray, nstep: int, ids: np.ndarray | None = None, forces: np.ndarray | None = None,
             bodies: np.ndarray | None = None) -> None:
        """Apply `ctrl` `[N, nu]` (MuJoCo clamps it to ctrlrange) and advance by `nstep` substeps the envs `ids`
        (`[n]` int, default all); the others, their ctrl and their warm start are left untouched.

        `forces` `[N, K, 6]` on the bodies `bodies` `[K]` are written into the stepped envs' state rows
        (`xfrc_applied` is part of mjSTATE_INTEGRATION, so the batch loads it into every substep) and zeroed after.
        """
        if forces is not None:
            if self._xfrc is None:
                self._xfrc = self._batch.bind("xfrc_applied")
            if ids is None:
                self._xfrc[:, bodies] = forces
            else:
                self._xfrc[np.ix_(ids, bodies)] = forces[ids]
        try:
            if ids is None:
                self._ctrl[:] = ctrl
                self._batch.step(nstep=nstep)
            else:
                self._ctrl[ids] = ctrl[ids]
                self._batch.step(ids=ids, nstep=nstep)
        finally:
            if forces is not None:
                self._xfrc[:, bodies] = 0.0

    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Gymnasium's reset of the envs `ids`: `mj_resetData` (the saved default rows), then `qpos` `[n, nq]`,
        `qvel` `[n, nv]` and `mj_forward`. The forward only refreshes derived fields, never the state row, so it
        runs only when one is read (the tracked body's xpos); the next step starts from the row either way."""
        self._state[ids] = self._reset_rows[ids]
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        if self._xpos is not None:
            self._batch.forward(ids)

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Gymnasium's `MujocoEnv.set_state` for the envs `ids`: write qpos/qvel, then `mj_forward`."""
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self._batch.forward(ids)

    def set_dynamics(self, ids: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """Per-env absolute model fields for the envs `ids` `[n]`: name -> `[n, *shape]` (geom_friction
        `[n, ngeom, 3]`, body_mass `[n, nbody]`, opt.gravity `[n, 3]`, ...). A field not expanded yet is
        expanded now (every env starts from the nominal value there)."""
        for name, value in fields.items():
            if name not in self._expanded:
                self._expanded[name] = self._batch.expand(name)
            self._expanded[name][ids] = value

    def dynamics(self, name: str) -> np.ndarray:
        """A copy of every env's model field `name`: `[N, *shape]`."""
        if name in self._expanded:
            return self._expanded[name].copy()
        value = self.model.opt.gravity if name == "opt.gravity" else getattr(self.model, name)
        return np.repeat(np.asarray(value)[None], self.num_envs, axis=0)

    def body_xpos(self) -> np.ndarray:
        """`[N, 3]` xpos of the tracked body, as left by the last call (one substep behind after a step)."""
        return self._xpos[:, self._track_body]

    def body_up(self, body: int) -> np.ndarray:
        """`[N]` the world-z component of body `body`'s own z axis in the current state (xmat's last entry: 1
        upright, -1 upside down). A forward of every env computes it: it refreshes derived fields only, never
        the state rows, so no later step changes (as `reset`'s forward); only the posture suite asks."""
        if self._xmat is None:
            self._xmat = self._batch.bind("xmat")
        self._batch.forward(np.arange(self.num_envs))
        return self._xmat[:, body, 8].copy()

    def cfrc_ext(self) -> np.ndarray:
        raise NotImplementedError("BatchPhysics does not compute cfrc_ext; use ThreadedPhysics")

    def field(self, name: str) -> np.ndarray:
        raise NotImplementedError("BatchPhysics copies no further MjData arrays; use ThreadedPhysics")

    def close(self) -> None:
        self._batch = None


class ThreadedPhysics:
    """N `MjModel`/`MjData` pairs stepped by `mj_step` + `mj_rnePostConstraint` on a thread pool.

    `fields` names further MjData arrays (`cinert`, `xipos`, ...) copied into `[N, *shape]` arrays after every
    step and state change; `field(name)` returns them.
    """

    needs_post_constraint = True

    def __init__(self, model: mujoco.MjModel, num_envs: int, num_threads: int, track_body: int | None = None,
                 post_constraint: bool = True, fields: tuple[str, ...] = ()):
        self.model = model
        self.num_envs = num_envs
        self._models = [copy.copy(model) for _ in range(num_envs)]
        self._datas = [mujoco.MjData(m) for m in self._models]
        self._post_constraint = post_constraint
        self._track_body = 0 if track_body is None else track_body
        self.qpos = np.zeros((num_envs, model.nq))
        self.qvel = np.zeros((num_envs, model.nv))
        self._xpos = np.zeros((num_envs, 3))
        self._cfrc_ext = np.zeros((num_envs, model.nbody, 6))
        self._fields = {name: np.zeros((num_envs, *getattr(self._datas[0], name).shape))
                        for name in dict.fromkeys(fields)}
        # contiguous chunks, one per thread; the calling thread runs the first
        num_threads = max(1, min(num_threads, num_envs))
        bounds = np.linspace(0, num_envs, num_threads + 1).astype(int)
        self._chunks = [range(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]
        self._pool = ThreadPoolExecutor(num_threads - 1) if num_threads > 1 else None
        for i in range(num_envs):
            mujoco.mj_forward(self._models[i], self._datas[i])
            self._read(i)

    def _read(self, i: int) -> None:
        d = self._datas[i]
        self.qpos[i] = d.qpos
        self.qvel[i] = d.qvel
        self._xpos[i] = d.xpos[self._track_body]
        if self._post_constraint:
            self._cfrc_ext[i] = d.cfrc_ext
        for name, array in self._fields.items():
            array[i] = getattr(d, name)

    def _step_chunk(self, envs: range | np.ndarray, ctrl: np.ndarray, nstep: int, forces: np.ndarray | None,
                    bodies: np.ndarray | None) -> None:
        for i in envs:
            m, d = self._models[i], self._datas[i]
            d.ctrl[:] = ctrl[i]
            if forces is not None:
                d.xfrc_applied[bodies] = forces[i]
            try:
                mujoco.mj_step(m, d, nstep)
                if self._post_constraint:
                    # Gymnasium v5 computes cfrc_ext (Ant's contact cost) with this call after every step; it
                    # counts xfrc_applied too, as it does in a Gymnasium env whose xfrc_applied is set
                    mujoco.mj_rnePostConstraint(m, d)
            finally:
                if forces is not None:
                    d.xfrc_applied[bodies] = 0.0
            self._read(i)

    def step(self, ctrl: np.ndarray, nstep: int, ids: np.ndarray | None = None, forces: np.ndarray | None = None,
             bodies: np.ndarray | None = None) -> None:
        """Apply `ctrl` `[N, nu]` and advance by `nstep` substeps the envs `ids` (`[n]` int, default all).

        `forces` `[N, K, 6]` go into each stepped env's `data.xfrc_applied[bodies]` for the step, zeroed after."""
        if ids is None:
            chunks = self._chunks
        else:
            # the subset split evenly over the same threads, so that a thinning batch keeps every thread busy
            chunks = [chunk for chunk in np.array_split(np.asarray(ids), len(self._chunks)) if len(chunk)]
            if not chunks:
                return
        if len(chunks) == 1:  # always so without a pool: one thread, one chunk
            self._step_chunk(chunks[0], ctrl, nstep, forces, bodies)
            return
        futures = [self._pool.submit(self._step_chunk, c, ctrl, nstep, forces, bodies) for c in chunks[1:]]
        self._step_chunk(chunks[0], ctrl, nstep, forces, bodies)
        for f in futures:
            f.result()

    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        for i in ids:
            mujoco.mj_resetData(self._models[i], self._datas[i])
        self.set_state(ids, qpos, qvel)

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Gymnasium's `MujocoEnv.set_state`: write qpos/qvel, then `mj_forward`, which leaves cfrc_ext as it was
        (zeros after `reset`'s mj_resetData), as Humanoid-v5's first observation has it."""
        for k, i in enumerate(ids):
            m, d = self._models[i], self._datas[i]
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            mujoco.mj_forward(m, d)
            self._read(i)

    def set_dynamics(self, ids: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """As `BatchPhysics.set_dynamics`: written into each env's own MjModel."""
        for name, value in fields.items():
            for k, i in enumerate(ids):
                _model_field(self._models[i], name)[:] = value[k]

    def dynamics(self, name: str) -> np.ndarray:
        """A copy of every env's model field `name`: `[N, *shape]`."""
        return np.stack([np.array(_model_field(m, name)) for m in self._models])

    def body_xpos(self) -> np.ndarray:
        return self._xpos

    def body_up(self, body: int) -> np.ndarray:
        """`[N]` the world-z component of body `body`'s own z axis in the current state, as
        `BatchPhysics.body_up`: each env's `mj_kinematics` (after a step, MjData's xmat is a substep behind),
        which the next step recomputes anyway; only the posture suite asks, so no step pays for it."""
        up = np.empty(self.num_envs)
        for i, (m, d) in enumerate(zip(self._models, self._datas)):
            mujoco.mj_kinematics(m, d)
            up[i] = d.xmat[body, 8]
        return up

    def cfrc_ext(self) -> np.ndarray:
        """`[N, nbody, 6]` external contact forces after the last step (as Gymnasium v5 computes them)."""
        return self._cfrc_ext

    def field(self, name: str) -> np.ndarray:
        """`[N, *shape]` the MjData array `name` (one of `fields`) after the last step or state change."""
        return self._fields[name]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _model_field(model: mujoco.MjModel, name: str) -> np.ndarray:
    """A model field by its `Batch.expand` name (MjOption's as `opt.<name>`), as a writable view."""
    return getattr(model.opt, name[4:]) if name.startswith("opt.") else getattr(model, name)


BACKENDS = ("auto", "batch", "threads")


def make_physics(model: mujoco.MjModel, num_envs: int, num_threads: int, *, backend: str,
                 needs_contact_forces: bool, track_body: int | None, fields: tuple[str, ...] = ()):
    """The backend called `backend`; "auto" takes the batch stepper unless the robot needs contact forces or
    further MjData arrays (`fields`), which only the threaded backend provides."""
    if backend not in BACKENDS:
        raise UserError(f"unknown physics backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend == "auto":
        backend = "threads" if needs_contact_forces or fields else "batch"
    if backend == "batch":
        if needs_contact_forces:
            raise UserError("this robot's reward reads contact forces (cfrc_ext) after the step, which "
                            "mujoco.batch does not compute; use backend='threads' or 'auto'")
        if fields:
            raise UserError(f"this robot reads MjData arrays ({', '.join(fields)}) that the batch backend does not "
                            "copy; use backend='threads' or 'auto'")
        return BatchPhysics(model, num_envs, num_threads, track_body)
    return ThreadedPhysics(model, num_envs, num_threads, track_body, post_constraint=needs_contact_forces,
                           fields=fields)
