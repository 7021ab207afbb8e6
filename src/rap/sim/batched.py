"""The batched simulator: N envs of one robot, stepped together, with adversary actions and dynamics changes.

One step (REFERENCE 1, 4):

1. the agent's action `[N, A]` is clipped to the robot's action bound, [-1, 1] (Humanoid: [-0.4, 0.4], its
   ctrlrange), and the adversary's `[N, A]` to [-eps, eps]; the physics
   receives their **sum**, unclipped (MuJoCo clamps ctrl to the actuators' ctrlrange itself);
2. every env advances `frame_skip` substeps in C (`rap.sim.physics`);
3. observation, reward (control cost on the unclipped sum) and termination are computed in numpy over the batch,
   exactly as Gymnasium's v5 environments compute them for one env;
4. envs whose episode ended (terminated, or truncated at the time limit, kept apart) are reset in the same step;
   their final observation is returned beside the first observation of the next episode, and each reset draws
   the env's next dynamics setting.

Optional external forces (`force_bodies` of the batch, `forces` of a step: RARL's force adversaries, REFERENCE
10) act on the named bodies through MuJoCo's `xfrc_applied` during step 2, for that agent step only. A batch
built with a `force_adversary` (`rap.envs.adversaries`) reads a step's adversary actions `[N, K * axes]` as
such forces instead of adding them to the agent's action (step 1 then sends the agent's clipped action alone).

An optional `active` mask steps only some envs: the others keep their state exactly (physics, warm start,
previous action, episode totals) and report reward 0, not terminated, not truncated. Evaluation runs one
episode per env and stops stepping an env once its episode has ended, instead of spending physics on it.

The agent's observation is Gymnasium's followed by the previous perturbed action (zeros after a reset).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from rap.envs.adversaries import ForceAdversary
from rap.envs.dynamics import (DYNAMICS_FIELDS, DynamicsSampler, DynamicsSetting, FixedDynamics, nominal_fields,
                               per_env_samplers)
from rap.envs.robots import AntHealth, HopperHealth, RobotSpec, get_robot, nominal_model
from rap.sim.physics import make_physics
from rap.util.errors import UserError

__all__ = ["ROOT_BODY", "BatchStep", "RobotBatch"]


ROOT_BODY = 1  # MuJoCo's body 0 is the world; body 1 is the root of a robot's tree (its torso: `torso_up`)


@dataclass
class BatchStep:
    """What one batched step returns; every array has the env axis first.

    Attributes:
        obs: `[N, obs_dim]` observation after the step (the next episode's first one where `done`).
        reward: `[N]` the agent's reward for this step.
        terminated: `[N]` bool, the episode reached a terminal state (no bootstrap).
        truncated: `[N]` bool, the episode hit the time limit (bootstrap from `final_obs`).
        final_obs: `[N, obs_dim]` the last observation of the finished episode where `done`, else equal to `obs`.
        episode_return, episode_length: `[N]` totals of the finished episode where `done`, else 0.
    """

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray
    episode_return: np.ndarray
    episode_length: np.ndarray

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated


def default_num_threads() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def checked_batch_sizes(robot: RobotSpec, num_envs, adversary_strength: float | None,
                        max_episode_steps: int | None) -> tuple[int, float, int]:
    """(num_envs, adversary strength, max episode steps) of a batch of `robot`, the last two defaulting to the
    robot's; UserError for a count below 1, or a strength that is negative or not finite. Both batch classes
    (`RobotBatch`, `rap.sim.generic.GenericBatch`) take their sizes through it."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise UserError(f"num_envs must be a positive integer, got {num_envs!r}")
    strength = robot.adversary_strength if adversary_strength is None else float(adversary_strength)
    if not np.isfinite(strength) or strength < 0:
        raise UserError(f"adversary_strength must be >= 0, got {adversary_strength!r}")
    steps = robot.max_episode_steps if max_episode_steps is None else max_episode_steps
    if steps < 1:
        raise UserError(f"max_episode_steps must be >= 1, got {max_episode_steps!r}")
    return int(num_envs), strength, steps


def widen_ctrlrange(model: mujoco.MjModel, eps: float) -> None:
    """Widen each limited actuator's ctrlrange `[nu, 2]` of `model` by `eps` on both sides, in place.

    Why (REFERENCE 14): MuJoCo clamps `ctrl` to ctrlrange, so with the agent at its bound a push of +-eps is
    either cut off or kept, and the robot meets the mean push (1 - eps / 2 on average for a saturated agent
    against a push of random sign) instead of a zero-mean one. Widened, the agent-plus-adversary sum that
    REFERENCE 1 composes reaches the robot as it is; the agent's own action is still clipped to its bound."""
    limited = model.actuator_ctrllimited.astype(bool)
    model.actuator_ctrlrange[limited, 0] -= eps
    model.actuator_ctrlrange[limited, 1] += eps


class RobotBatch:
    """N envs of one robot stepped together.

    Args:
        robot: a robot name (`hopper`, `halfcheetah`, `ant`, `walker2d`, `swimmer`, `humanoid`) or a `RobotSpec`.
        num_envs: N.
        dynamics: one `DynamicsSetting` or sampler for all envs, or a sequence of N (one per env). A sampler is
            drawn from at every reset of an env; a fixed setting is applied once.
        adversary_strength: eps; defaults to the robot's (REFERENCE 1).
        observe_previous_action: append the previous perturbed action `[A]` to the observation.
        max_episode_steps: the time limit (1000 in v5).
        num_threads: physics threads (default: the machine's cores, at most 8).
        seed: seeds every random draw (reset noise and dynamics samples) of this batch.
        autoreset: reset finished envs inside `step` (the batch's normal mode); False leaves them to `reset`,
            and until then they may only be left out of `step`'s `active` mask.
        backend: "auto", "batch" or "threads" (see `rap.sim.physics`).
        force_bodies: names of the K bodies that `step`'s `forces` push (e.g. `("torso",)`); default none. An
            unknown name is a UserError that lists the robot's bodies.
        clamp_perturbed_action: True (the paper's code): MuJoCo clamps the perturbed sum to the actuators'
            ctrlrange, so where the agent saturates its action the adversary can only push back from the bound.
            False: each limited actuator's ctrlrange is widened by eps on both sides, so the adversary's push reaches
            the robot whole (REFERENCE 14); an agent alone is unaffected, as its action is clipped to the bound.
        force_adversary: makes the adversary a force adversary (RARL): `step`'s `adversary_action` is then
            `[N, adversary_dim]` in [-1, 1] (clipped), scaled to forces on its bodies; it replaces `force_bodies`.
    """

    def __init__(self, robot: str | RobotSpec, num_envs: int, *,
                 dynamics: DynamicsSetting | DynamicsSampler | Sequence | None = None,
                 adversary_strength: float | None = None, observe_previous_action: bool = True,
                 max_episode_steps: int | None = None, num_threads: int | None = None, seed: int | None = None,
                 autoreset: bool = True, backend: str = "auto", force_bodies: Sequence[str] = (),
                 force_adversary: ForceAdversary | None = None, clamp_perturbed_action: bool = True):
        self.robot = get_robot(robot)
        self.num_envs, self.adversary_strength, self.max_episode_steps = checked_batch_sizes(
            self.robot, num_envs, adversary_strength, max_episode_steps)
        self.observe_previous_action = bool(observe_previous_action)
        self.autoreset = autoreset

        self.nominal = nominal_model(self.robot.name)
        model = copy.copy(self.nominal)
        self.clamp_perturbed_action = bool(clamp_perturbed_action)
        if not self.clamp_perturbed_action:
            widen_ctrlrange(model, self.adversary_strength)
        self.nq, self.nv, self.action_dim = model.nq, model.nv, model.nu
        self.dt = model.opt.timestep * self.robot.frame_skip
        self._forward_body = (None if self.robot.forward_body is None
                              else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.robot.forward_body))
        if force_adversary is not None and len(force_bodies):
            raise ValueError("give force_bodies or a force_adversary (whose bodies they are), not both")
        self.force_adversary = force_adversary
        self.force_bodies, self._force_body_ids = self._resolve_force_bodies(
            model, force_adversary.bodies if force_adversary is not None else force_bodies)
        # MjData arrays beyond qpos/qvel: the observation's (Humanoid), and xipos for a centre-of-mass forward term
        fields = tuple(name for name, _ in self.robot.obs_data_fields)
        fields += ("xipos",) if self.robot.forward_mass_center else ()
        self.physics = make_physics(model, self.num_envs, num_threads or default_num_threads(), backend=backend,
                                    needs_contact_forces=self.robot.uses_contact_forces,
                                    track_body=self._forward_body, fields=fields)
        data = mujoco.MjData(model)
        extra_obs = sum(getattr(data, name)[first:].size for name, first in self.robot.obs_data_fields)
        self.gym_obs_dim = self.nq - self.robot.qpos_skip + self.nv + extra_obs
        self.obs_dim = self.gym_obs_dim + (self.action_dim if self.observe_previous_action else 0)

        self._resolved: dict[DynamicsSetting, dict[str, np.ndarray]] = {}
        self._nominal_fields = nominal_fields(self.nominal)
        # the fields every dynamics write sets: the paper's two always (a batch's per-env copies of them exist
        # from the start), others once a setting changes them (DYNAMICS_FIELDS)
        self._written_fields = {"geom_friction", "body_mass"}
        self._samplers = per_env_samplers(dynamics, self.num_envs)
        for sampler in self._samplers:  # fail now, not at the first reset, on unknown geoms or bodies
            if isinstance(sampler, FixedDynamics):
                self._resolve(sampler.setting)
        self.settings: list[DynamicsSetting] = [FixedDynamics().setting] * self.num_envs
        self._rng = np.random.default_rng(seed)
        # every env's current body masses, for a centre-of-mass forward term (Humanoid-v5 uses the changed ones)
        self._body_mass = np.tile(self.nominal.body_mass, (self.num_envs, 1))
        self._prev_action = np.zeros((self.num_envs, self.action_dim))
        self._forward_position = np.zeros(self.num_envs)
        self._episode_return = np.zeros(self.num_envs)
        self._episode_length = np.zeros(self.num_envs, dtype=np.int64)
        # False before the first reset, and (autoreset=False) from an episode's end until the next reset
        self._episode_running = np.zeros(self.num_envs, dtype=bool)

    def _resolve_force_bodies(self, model: mujoco.MjModel, names: Sequence[str]) -> tuple[tuple[str, ...], np.ndarray]:
        """The names of `force_bodies` as a tuple and their body ids `[K]`; UserError on an unknown or repeated
        name (the world body cannot be pushed)."""
        names = (names,) if isinstance(names, str) else tuple(names)
        bodies = [model.body(i).name for i in range(1, model.nbody) if model.body(i).name]
        ids = []
        for name in names:
            if not isinstance(name, str) or name not in bodies:
                raise UserError(f"unknown force body {name!r} for {self.robot.name}; its bodies are "
                                f"{', '.join(bodies)}")
            ids.append(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))
        if len(set(names)) != len(names):
            raise UserError(f"force_bodies names a body twice: {', '.join(names)}")
        return names, np.array(ids, dtype=np.int64)

    @property
    def adversary_dim(self) -> int:
        """The size of an adversary action: the robot's action size, or a force adversary's output size."""
        return self.action_dim if self.force_adversary is None else self.force_adversary.output_dim

    # ----------------------------------------------------------------------------------------------- dynamics
    def _resolve(self, setting: DynamicsSetting) -> dict[str, np.ndarray]:
        """A setting's absolute model fields (`DynamicsSetting.model_fields`, cached); the fields it changes
        from nominal join the ones every later dynamics write sets, so that an env leaving a setting returns
        to nominal there."""
        if setting not in self._resolved:
            fields = setting.model_fields(self.nominal)
            self._resolved[setting] = fields
            self._written_fields.update(name for name, value in fields.items()
                                        if not np.array_equal(value, self._nominal_fields[name]))
        return self._resolved[setting]

    def _draw_dynamics(self, ids: np.ndarray, first: bool) -> None:
        """Give the envs `ids` their next setting; fixed settings are applied only on the first reset."""
        chosen: dict[int, DynamicsSetting] = {}
        by_sampler: dict[int, list[int]] = {}
        for i in ids:
            sampler = self._samplers[i]
            if isinstance(sampler, FixedDynamics) and not first:
                continue
            by_sampler.setdefault(id(sampler), []).append(int(i))
        for envs in by_sampler.values():
            for i, setting in zip(envs, self._samplers[envs[0]].sample(self._rng, len(envs))):
                chosen[i] = setting
        if not chosen:
            return
        env_ids = np.fromiter(chosen, dtype=np.int64)
        resolved = [self._resolve(chosen[i]) for i in env_ids]
        self.physics.set_dynamics(env_ids, {name: np.stack([r[name] for r in resolved])
                                            for name in DYNAMICS_FIELDS if name in self._written_fields})
        self._body_mass[env_ids] = np.stack([r["body_mass"] for r in resolved])
        for i in env_ids:
            self.settings[i] = chosen[i]

    # -------------------------------------------------------------------------------------------------- reset
    def _reset_envs(self, ids: np.ndarray, first: bool = False) -> None:
        self._draw_dynamics(ids, first)
        n = len(ids)
        noise = self.robot.reset_noise
        qpos = self.nominal.qpos0 + self._rng.uniform(-noise.scale, noise.scale, size=(n, self.nq))
        if noise.qvel_distribution == "uniform":
            qvel = self._rng.uniform(-noise.scale, noise.scale, size=(n, self.nv))
        else:
            qvel = noise.scale * self._rng.standard_normal(size=(n, self.nv))
        self.physics.reset(ids, qpos, qvel)
        self._prev_action[ids] = 0.0
        self._episode_return[ids] = 0.0
        self._episode_length[ids] = 0
        self._forward_position[ids] = self._read_forward_position()[ids]

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every env (drawing new dynamics); returns the observation `[N, obs_dim]`."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_envs(np.arange(self.num_envs), first=True)
        self._episode_running[:] = True
        return self.observe()

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Set every env's `qpos` `[N, nq]` and `qvel` `[N, nv]`, like Gymnasium's `MujocoEnv.set_state`."""
        qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if qpos.shape != (self.num_envs, self.nq) or qvel.shape != (self.num_envs, self.nv):
            raise ValueError(f"set_state needs qpos [{self.num_envs}, {self.nq}] and qvel "
                             f"[{self.num_envs}, {self.nv}], got {qpos.shape} and {qvel.shape}")
        self.physics.set_state(np.arange(self.num_envs), qpos, qvel)
        self._forward_position[:] = self._read_forward_position()

    # --------------------------------------------------------------------------------------------- observing
    def _read_forward_position(self) -> np.ndarray:
        """`[N]` the coordinate whose change is forward progress: qpos[0], the forward body's xpos x, or the x of
        the centre of mass (Humanoid-v5's `mass_center`: sum of body_mass * xipos over sum of body_mass)."""
        if self.robot.forward_mass_center:
            mass = self._body_mass
            return np.sum(mass * self.physics.field("xipos")[:, :, 0], axis=1) / np.sum(mass, axis=1)
        if self._forward_body is None:
            return self.physics.qpos[:, 0].copy()
        return self.physics.body_xpos()[:, 0].copy()

    def observe(self) -> np.ndarray:
        """`[N, obs_dim]`: qpos without the skipped entries, qvel (clipped for Hopper and Walker2d), the robot's
        further MjData arrays (Humanoid), previous action."""
        qvel = self.physics.qvel
        if self.robot.qvel_clip is not None:
            qvel = np.clip(qvel, -self.robot.qvel_clip, self.robot.qvel_clip)
        parts = [self.physics.qpos[:, self.robot.qpos_skip:], qvel]
        for name, first in self.robot.obs_data_fields:
            parts.append(self.physics.field(name)[:, first:].reshape(self.num_envs, -1))
        if self.observe_previous_action:
            parts.append(self._prev_action)
        return np.concatenate(parts, axis=1)

    def torso_up(self) -> np.ndarray:
        """`[N]` how upright each env's root body is: the world-z component of its own z axis (1 upright, -1 on
        its back). The root is the model's first body after the world (`ROOT_BODY`), the torso of every built-in
        robot."""
        return self.physics.body_up(ROOT_BODY)

    def _healthy(self) -> np.ndarray:
        """`[N]` bool, Gymnasium v5's `is_healthy` evaluated over the batch."""
        qpos, qvel = self.physics.qpos, self.physics.qvel
        health = self.robot.health
        if isinstance(health, HopperHealth):
            z, angle = qpos[:, 1], qpos[:, 2]
            healthy = ((health.z_range[0] < z) & (z < health.z_range[1])
                       & (health.angle_range[0] < angle) & (angle < health.angle_range[1]))
            if health.state_range is None:  # Walker2d-v5
                return healthy
            lo, hi = health.state_range
            state_ok = (np.all((lo < qpos[:, 2:]) & (qpos[:, 2:] < hi), axis=1)
                        & np.all((lo < qvel) & (qvel < hi), axis=1))
            return state_ok & healthy
        if isinstance(health, AntHealth):
            z = qpos[:, 2]
            lo, hi = health.z_range
            healthy = (lo <= z) & (z <= hi) if health.closed else (lo < z) & (z < hi)
            if health.require_finite:
                healthy = np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1) & healthy
            return healthy
        return np.ones(self.num_envs, dtype=bool)

    # --------------------------------------------------------------------------------------------------- step
    def compose_action(self, agent_action: np.ndarray, adversary_action: np.ndarray | None) -> np.ndarray:
        """REFERENCE 1: clip(agent, -b, b) + clip(adversary, -eps, eps), not clipped again: `[N, A]`; b is the
        robot's action bound (1, Humanoid 0.4)."""
        agent_action = np.asarray(agent_action, dtype=np.float64)
        if agent_action.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"agent actions must be [{self.num_envs}, {self.action_dim}], got {agent_action.shape}")
        bound = self.robot.action_bound
        action = np.clip(agent_action, -bound, bound)
        if adversary_action is not None:
            adversary_action = np.asarray(adversary_action, dtype=np.float64)
            if adversary_action.shape != action.shape:
                raise ValueError(f"adversary actions must be [{self.num_envs}, {self.action_dim}], "
                                 f"got {adversary_action.shape}")
            eps = self.adversary_strength
            action = action + np.clip(adversary_action, -eps, eps)
        return action

    def _active_mask(self, active: np.ndarray | None) -> np.ndarray:
        """`[N]` bool: the envs this step advances (all when `active` is None)."""
        if active is None:
            mask = np.ones(self.num_envs, dtype=bool)
            if self._episode_running.all():  # the training loop's case: nothing waits for a reset
                return mask
        else:
            mask = np.asarray(active)
            if mask.dtype != bool or mask.shape != (self.num_envs,):
                raise ValueError(f"active must be a bool mask of shape [{self.num_envs}], got dtype {mask.dtype} "
                                 f"and shape {mask.shape}")
        waiting = np.flatnonzero(mask & ~self._episode_running)
        if len(waiting):
            raise RuntimeError(f"call reset() before step(): env(s) {waiting[:8].tolist()} have no episode running; "
                               "with autoreset=False leave finished envs out of `active`")
        return mask

    def _check_forces(self, forces: np.ndarray | None) -> np.ndarray | None:
        """`forces` as float64 `[N, K, 6]`, or None; ValueError on another shape or a non-finite value."""
        if forces is None:
            return None
        if not len(self.force_bodies):
            raise ValueError("forces given, but this batch has no force_bodies; pass RobotBatch(..., "
                             "force_bodies=(...)) to name the bodies they push")
        forces = np.asarray(forces, dtype=np.float64)
        shape = (self.num_envs, len(self.force_bodies), 6)
        if forces.shape != shape:
            raise ValueError(f"forces must be [{shape[0]}, {shape[1]}, 6] (envs, force_bodies "
                             f"{', '.join(self.force_bodies)}, force xyz + torque xyz), got {forces.shape}")
        if not np.isfinite(forces).all():
            raise ValueError("forces must be finite")
        return forces

    def step(self, agent_action: np.ndarray, adversary_action: np.ndarray | None = None,
             active: np.ndarray | None = None, forces: np.ndarray | None = None) -> BatchStep:
        """Advance the envs by one agent step; see the module docstring for the order of things.

        Args:
            agent_action: `[N, A]`; rows of inactive envs are ignored.
            adversary_action: `[N, A]` (a force adversary's: `[N, adversary_dim]`) or None for no adversary;
                rows of inactive envs are ignored.
            active: `[N]` bool, the envs to step (default all). Inactive envs keep their state bit for bit, get
                reward 0 and terminated = truncated = False, and their `obs` row repeats their current one.
            forces: `[N, K, 6]` external force (xyz) and torque (xyz) in the world frame on each of the K
                `force_bodies`, as rows of MuJoCo's `xfrc_applied`, or None for none. They act for this step's
                `frame_skip` substeps only (also in the contact forces `cfrc_ext` that Ant's contact cost and
                Humanoid's observation read after the step, as in a Gymnasium env with `xfrc_applied` set) and
                are cleared after it, so they neither reach the next step nor an env reset at this step's end.
                Not clipped here: a force adversary's bound (RRLS: +-3) is the caller's. Rows of inactive envs
                are ignored.
        """
        stepped = self._active_mask(active)
        if self.force_adversary is not None and adversary_action is not None:
            if forces is not None:
                raise ValueError("a force adversary's batch takes its forces from adversary_action; give no forces")
            forces = self.force_adversary.forces(adversary_action)
            if forces.shape[0] != self.num_envs:
                raise ValueError(f"adversary actions must be [{self.num_envs}, {self.adversary_dim}], "
                                 f"got {np.shape(adversary_action)}")
            adversary_action = None
        action = self.compose_action(agent_action, adversary_action)
        forces = self._check_forces(forces)
        robot = self.robot
        push = {} if forces is None else {"forces": forces, "bodies": self._force_body_ids}

        if active is None:
            self.physics.step(action, robot.frame_skip, **push)
        elif stepped.any():
            self.physics.step(action, robot.frame_skip, np.flatnonzero(stepped), **push)

        forward_position = self._read_forward_position()
        forward_velocity = (forward_position - self._forward_position) / self.dt
        self._forward_position = forward_position
        # the control cost is on the perturbed, unclipped sum (REFERENCE 1)
        reward = robot.forward_reward_weight * forward_velocity - robot.ctrl_cost_weight * np.sum(action**2, axis=1)
        every = active is None  # all envs stepped: no row to mask (the rollout's case, at every step)
        if robot.health is not None:
            healthy = self._healthy()
            reward = reward + robot.healthy_reward * healthy
            terminated = ~healthy if every else ~healthy & stepped
        else:
            terminated = np.zeros(self.num_envs, dtype=bool)
        if robot.uses_contact_forces:
            lo, hi = robot.contact_force_range
            contact = np.clip(self.physics.cfrc_ext(), lo, hi)
            contact_cost = robot.contact_cost_weight * np.sum(contact**2, axis=(1, 2))
            if robot.contact_cost_range != (-np.inf, np.inf):  # Humanoid-v5 clips the whole cost
                contact_cost = np.clip(contact_cost, *robot.contact_cost_range)
            reward = reward - contact_cost
        if not every:
            reward = np.where(stepped, reward, 0.0)
        return finish_step(self, action, reward, terminated, None if every else stepped)

    def close(self) -> None:
        self.physics.close()


def finish_step(batch, action: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
                stepped: np.ndarray) -> BatchStep:
    """The end of a step that every batch shares (this one and `rap.sim.generic.GenericBatch`): remember the
    perturbed `action` `[N, A]` for the observation, add `reward` `[N]` to the episode totals, truncate at the
    time limit, and reset the envs whose episode ended (`terminated` `[N]`) or leave them out (autoreset=False),
    keeping their final observation. `stepped` `[N]` are the envs this step advanced, None for all of them (the
    rollout's case, which skips the masking: a step costs some 40 small numpy calls, each several times slower
    after the physics than warm, docs/research/speed-history.md, "The paper preset's remaining overheads")."""
    if stepped is None:
        batch._prev_action = action  # this step's own array (compose_action's), kept rather than copied
        batch._episode_return += reward
        batch._episode_length += 1
        truncated = batch._episode_length >= batch.max_episode_steps
    else:
        batch._prev_action = np.where(stepped[:, None], action, batch._prev_action)
        batch._episode_return += reward
        batch._episode_length += stepped
        truncated = (batch._episode_length >= batch.max_episode_steps) & stepped
    obs = batch.observe()
    done = terminated | truncated
    episode_return = np.where(done, batch._episode_return, 0.0)
    episode_length = np.where(done, batch._episode_length, 0)
    final_obs = obs
    if done.any():
        final_obs = obs.copy()
        ids = np.flatnonzero(done)
        if batch.autoreset:
            batch._reset_envs(ids)
            obs[ids] = batch.observe()[ids]
        else:
            batch._episode_running[ids] = False
    return BatchStep(obs, reward, terminated, truncated, final_obs, episode_return, episode_length)
