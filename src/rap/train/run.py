"""A training run as a directory (DESIGN decision 6, docs/RUN_DIR.md): start, checkpoint, resume, export.

Crash safety: every file is written to a temporary name and moved into place (`os.replace` is atomic), so a
run killed at any instant leaves either the old or the new version of each file, never a torn one. The
checkpoint holds the metrics rows it covers, and a resumed run rewrites `metrics.csv` from them: rows written
after the last checkpoint are dropped and redone, so the file never has a gap or a duplicate iteration.
What a resume cannot restore is the middle of the episodes that were running at the kill: the envs start new
episodes (seeded from the run's seed and the iteration), everything else (weights, optimizers, filters, KL
coefficients, reward scale, random streams) continues exactly.

Interrupts: SIGINT (Ctrl-C) or SIGTERM during training lets the iteration in progress finish, saves the
checkpoint and the policies of it (metrics.csv then holds exactly the iterations the checkpoint covers), and
raises `rap.util.interrupts.Interrupted`, a KeyboardInterrupt saying where the run stopped and how to resume it;
`rap train` prints that line and exits 130 (SIGINT) or 143 (SIGTERM). A second signal meanwhile is only noted.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shlex
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rap.envs.robots import get_robot
from rap.train.config import TrainConfig, config_from_dict
from rap.train.loop import Trainer
from rap.train.validation import AgentSelection, Validator
from rap.util.errors import UserError
from rap.util.files import atomic_write_bytes, atomic_write_text, check_output_dir
from rap.util.interrupts import Interrupted, StopSignals, signal_name
from rap.util.names import CHECKPOINT_FORMAT, POLICY_FORMAT, VALIDATION_RETURN
from rap.util.progress import progress_bar
from rap.util.provenance import record_session
from rap.util.tensorboard import ScalarWriter

__all__ = ["budget_line", "delivered_agent_line", "export_policies", "finished_env_steps", "resume_run", "start_run"]

CHECKPOINT = "checkpoint.npz"
LAST_AGENT = "agent_last.onnx"  # with validation: the last iterate, beside the delivered agent.onnx


# ------------------------------------------------------------------------------------------------ files
def metrics_columns(rows: list[dict]) -> list[str]:
    """Every column of the rows, in the order they first appear: a run resumed by a newer rap logs columns its
    older rows lack (they read as empty, NaN to `read_metrics`)."""
    return list(dict.fromkeys(key for row in rows for key in row))


def metrics_csv(rows: list[dict]) -> str:
    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=metrics_columns(rows), restval="", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buffer.getvalue()


def append_metrics_row(path: Path, row: dict, write_header: bool, columns: list[str] | None = None) -> None:
    """Append one row in the file's `columns` (default: the row's own) and flush it to disk (a torn last line is
    dropped on resume by the rewrite)."""
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns or list(row), restval="", lineterminator="\n")
        if write_header:
            writer.writeheader()
        writer.writerow(row)
        handle.flush()
        os.fsync(handle.fileno())


# ------------------------------------------------------------------------------------------ checkpoints
def save_checkpoint(trainer: Trainer, run_dir: Path, rows: list[dict]) -> None:
    """Everything needed to continue, in one `.npz`: named arrays plus one JSON string, so loading it runs no
    pickle (`numpy.load(..., allow_pickle=False)`).

    The JSON is stored as its UTF-8 bytes (a uint8 array) and the archive is deflated (`savez_compressed`): a
    numpy string array takes 4 bytes a character, and the metrics rows are most of the JSON, so a Hopper RAP-3
    run's last checkpoint is about a quarter of what it was (docs/RUN_DIR.md gives the sizes). A study carries
    its unfinished runs' checkpoints in git (docs/STUDY_DIR.md), so their size is the repository's growth.
    """
    arrays = {f"agent/{name}": value for name, value in trainer.agent.state_arrays().items()}
    if trainer.adversaries is not None:
        arrays.update({f"adversaries/{name}": value for name, value in trainer.adversaries.state_arrays().items()})
    if trainer.reward_scaler is not None:
        arrays.update({f"reward_scaler/{name}": value
                       for name, value in trainer.reward_scaler.state_arrays().items()})
    arrays.update({f"sampler/{name}": value for name, value in trainer.sampler.state_arrays().items()})
    if trainer.selection.best_policy:
        arrays["selection/policy"] = np.frombuffer(trainer.selection.best_policy, dtype=np.uint8)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "iteration": trainer.iteration,
        "env_steps": trainer.env_steps,
        "wall_seconds": trainer.wall_seconds,
        "episodes_finished": trainer.episodes_finished,
        "rng": trainer.rng.bit_generator.state,
        "action_noise_rng": trainer.noise_rng.bit_generator.state,
        "recent_returns": list(trainer.recent_returns),
        "recent_lengths": list(trainer.recent_lengths),
        "selection": trainer.selection.to_meta(),
        "metrics": [{key: _plain(value) for key, value in row.items()} for row in rows],
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    atomic_write_bytes(run_dir / CHECKPOINT, buffer.getvalue())
    atomic_write_text(run_dir / "checkpoint.json", json.dumps(
        {"iteration": trainer.iteration, "env_steps": trainer.env_steps, "saved_at": time.time()}, indent=2))


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def load_checkpoint(run_dir: Path) -> dict | None:
    """The checkpoint's arrays and its `meta` (decoded), or None when the run has none yet."""
    path = run_dir / CHECKPOINT
    if not path.exists():
        if (run_dir / "checkpoint.pt").exists():
            raise UserError(f"{run_dir} holds a checkpoint.pt from an older rap (PyTorch); this version cannot "
                            "resume it. Evaluate its exported policies, or retrain with another --out")
        return None
    try:
        with np.load(path, allow_pickle=False) as archive:
            state = {name: archive[name] for name in archive.files}
        meta = json.loads(_meta_text(state.pop("meta")))
    except Exception as error:  # a damaged archive can fail in zipfile, numpy or json with many error types
        raise UserError(f"{path} is corrupt ({type(error).__name__}); it cannot be resumed. Start a new run "
                        "with another --out, or restore the file") from error
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"{path} is not a rap checkpoint (format {CHECKPOINT_FORMAT} expected)")
    state["meta"] = meta
    return state


def _meta_text(meta: np.ndarray) -> str:
    """The checkpoint's JSON: UTF-8 bytes in a uint8 array, or, in a checkpoint written before those, a numpy
    string (which still loads)."""
    if meta.dtype == np.uint8:
        return meta.tobytes().decode()
    if meta.dtype.kind != "U":
        raise ValueError(f"meta has dtype {meta.dtype}")
    return str(meta)


def _prefixed(state: dict, prefix: str) -> dict:
    return {name[len(prefix) + 1:]: value for name, value in state.items() if name.startswith(prefix + "/")}


def restore(trainer: Trainer, state: dict) -> list[dict]:
    """Load a checkpoint into a freshly built trainer; returns the metrics rows it covers."""
    meta = state["meta"]
    try:
        trainer.agent.load_state_arrays(_prefixed(state, "agent"))
        if trainer.adversaries is not None:
            trainer.adversaries.load_state_arrays(_prefixed(state, "adversaries"))
        if trainer.reward_scaler is not None:
            trainer.reward_scaler.load_state_arrays(_prefixed(state, "reward_scaler"))
        if "action_noise_rng" in meta:
            trainer.noise_rng.bit_generator.state = meta["action_noise_rng"]
        else:
            # a checkpoint from before the action noise was drawn on the host holds a JAX key instead: go on
            # from a generator seeded by its words, deterministically, on a stream of its own
            trainer.noise_rng = np.random.default_rng(np.asarray(state["rollout_key"], dtype=np.uint32))
        if "sampler/estimates" in state:
            trainer.sampler.load_state_arrays(_prefixed(state, "sampler"))
        trainer.rng.bit_generator.state = meta["rng"]
        trainer.selection = AgentSelection.from_checkpoint(meta.get("selection"), state.get("selection/policy"))
    except (KeyError, ValueError) as error:
        raise UserError(f"the checkpoint does not fit this run's config ({error}); was config.json edited?") \
            from error
    trainer.iteration = int(meta["iteration"])
    trainer.env_steps = int(meta["env_steps"])
    trainer.wall_seconds = float(meta["wall_seconds"])
    trainer.episodes_finished = int(meta["episodes_finished"])
    trainer.recent_returns.extend(meta["recent_returns"])
    trainer.recent_lengths.extend(meta["recent_lengths"])
    # new episodes, seeded by the run's seed and the iteration, so that a resume is itself repeatable
    trainer.restart_episodes(seed=trainer.config.seed + 7919 * trainer.iteration)
    return list(meta["metrics"])


# ----------------------------------------------------------------------------------------------- export
def export_policies(trainer: Trainer, run_dir: Path) -> None:
    """`agent.onnx`, `adversary_<k>.onnx` and `policy.json` (the contract in docs/RUN_DIR.md). Once a run has
    validated its agent (`validation_every`), `agent.onnx` is the best validated agent so far and
    `agent_last.onnx` the last iterate (rap.train.validation)."""
    config = trainer.config
    robot = get_robot(config.robot)
    selection = trainer.selection
    if selection.best_policy:
        atomic_write_bytes(run_dir / "agent.onnx", selection.best_policy)
        trainer.agent.export(0, str(run_dir / LAST_AGENT), action_bound=robot.action_bound)
    else:
        trainer.agent.export(0, str(run_dir / "agent.onnx"), action_bound=robot.action_bound)
    adversary_files = []
    force = config.force_adversary
    # an action adversary's output is clipped to eps by the simulator; a force adversary's to [-1, 1], which the
    # simulator scales to its bound (rap.envs.adversaries)
    adversary_bound = config.resolved_adversary_strength if force is None else 1.0
    for k in range(config.num_adversaries):
        name = f"adversary_{k}.onnx"
        trainer.adversaries.export(k, str(run_dir / name), action_bound=adversary_bound)
        adversary_files.append(name)
    if robot.generic:  # a robot file's env makes its own observation
        layout = [[f"{robot.gymnasium_id}'s observation", trainer.sim.gym_obs_dim]]
    else:
        layout = [[f"qpos[{robot.qpos_skip}:]", trainer.sim.nq - robot.qpos_skip],
                  ["qvel" + (f" (clipped to +-{robot.qvel_clip:g})" if robot.qvel_clip else ""), trainer.sim.nv]]
        layout += [[f"{name}[{first}:]", trainer.sim.physics.field(name)[0, first:].size]
                   for name, first in robot.obs_data_fields]
    if config.observe_previous_action:
        layout.append(["previous perturbed action", trainer.action_dim])
    policy = {
        "format": POLICY_FORMAT, "robot": robot.key, "gymnasium_id": robot.gymnasium_id,
        "obs_dim": trainer.obs_dim, "action_dim": trainer.action_dim, "observation_layout": layout,
        "observe_previous_action": config.observe_previous_action, "action_bound": robot.action_bound,
        "agent": "agent.onnx",
        # the delivered agent's iteration and env steps, its mean validation return, and the last iterate's file
        "selection": None if not selection.best_policy else {
            **selection.to_meta(), "last_agent": LAST_AGENT, "validation_points": config.validation_points,
            "validation_episodes": config.validation_episodes},
        "adversary_strength": config.resolved_adversary_strength, "adversaries": adversary_files,
        "clamp_perturbed_action": config.clamp_perturbed_action,
        "adversary_kind": config.adversary_kind, "force_adversary": None if force is None else force.to_dict(),
        "method": config.method, "num_adversaries": config.num_adversaries,
        "domain_randomization": config.domain_randomization, "friction_range": config.friction_range,
        "dr_friction_range": config.dr_friction_range,
        "seed": config.seed, "env_steps": trainer.env_steps,
    }
    atomic_write_text(run_dir / "policy.json", json.dumps(policy, indent=2))


# -------------------------------------------------------------------------------------------------- runs
# A testing hook (docs/RUN_DIR.md): with RAP_TEST_PAUSE_AFTER_ITERATION=N (or N:PATH, for a run directory whose
# path ends with PATH only), the process stops itself with SIGSTOP once iteration N is completely written, so that
# a test can kill it at a known point between iterations N and N + 1.
PAUSE_AFTER_ITERATION = "RAP_TEST_PAUSE_AFTER_ITERATION"


def _pause_for_test() -> None:
    """Stop this process with SIGSTOP (the hook above) and, once it is continued, give a SIGINT or SIGTERM sent
    while it was stopped the time to reach its handler before the loop checks for it. The kernel may hand such
    a signal to any of the process's threads (the physics pool's, say); CPython then runs the Python handler in
    the main thread at its next check for pending calls, which the sleep's return is, but only once the other
    thread's C-level handler has flagged it: without the wait the loop could check first and train one
    iteration more (seen once in CI, 24 Dec)."""
    os.kill(os.getpid(), signal.SIGSTOP)
    time.sleep(0.1)


def _pause_iteration(run_dir: Path) -> int | None:
    value = os.environ.get(PAUSE_AFTER_ITERATION, "").strip()
    if not value:
        return None
    iteration, _, suffix = value.partition(":")
    suffix = suffix.strip("/")
    if suffix and not run_dir.resolve().as_posix().endswith("/" + suffix):
        return None
    return int(iteration)


# Below this policy std (mean over action dimensions) the agent has nearly stopped exploring: docs/REFERENCE.md
# section 11 measured every 5M-step run of the annealed `fast` preset ending at 0.016-0.031, its updates clipped
# on 40-57% of their samples from a std of 0.10-0.14 on; the healthy 1M-step runs ended near 0.2. The fast
# preset's floor (std + 0.1, docs/DESIGN.md decision 11) keeps its agents above it: a run that lowers or drops
# the floor, or the paper preset's, can reach it.
LOW_STD_WARNING = 0.05


def low_std_warning(row: dict) -> str:
    """The one-line warning a run prints, once a session, when its agent's std falls below LOW_STD_WARNING."""
    return (f"rap: warning: the agent's policy std is {row['agent_std']:.3f} at iteration {row['iteration']:,} "
            f"(below {LOW_STD_WARNING}): exploration has nearly stopped and the updates may leave PPO's trust "
            "region (docs/REFERENCE.md section 11); see agent_std and agent_clip_fraction in metrics.csv")


def budget_line(config: TrainConfig, start_iteration: int = 0) -> str:
    """What a run will train, said before it starts: the budget is rounded up to whole iterations."""
    iterations, per_iteration = config.num_iterations, config.samples_per_iteration
    total = iterations * per_iteration
    how = f"{iterations:,} iterations of {per_iteration:,}"
    if total != config.total_steps:
        how = f"{config.total_steps:,} rounded up to {how}"
    line = f"training {total:,} env steps ({how})"
    return line + (f", continuing after iteration {start_iteration:,}" if start_iteration else "")


# a validating run's metrics columns (`validate_agent` fills them in this order), empty between validations
VALIDATION_COLUMNS = (VALIDATION_RETURN, "validation_best_return", "validation_best_iteration", "validation_seconds")
NOT_VALIDATED = dict.fromkeys(VALIDATION_COLUMNS, np.nan)
VALIDATED_DIR = "validated"  # with validation_keep_agents: every validated agent (docs/RUN_DIR.md)


def validated_agent_name(iteration: int) -> str:
    """The file name a kept validated agent of `iteration` has in the run's validated/ folder."""
    return f"agent_{iteration:07d}.onnx"


def validate_agent(trainer: Trainer, validator: Validator, keep_dir: Path | None = None) -> dict:
    """Validate the agent as it is after this iteration and offer it to the run's selection (and, with a
    `keep_dir`, keep it there as `agent_<iteration>.onnx`); the metrics row's validation columns: this agent's
    mean validation return, the best so far and the seconds it took (counted in the run's wall time)."""
    tick = time.perf_counter()
    mean_return = float(validator.returns(trainer.agent).mean())
    policy = trainer.agent.policy_onnx(0, action_bound=get_robot(trainer.config.robot).action_bound)
    trainer.selection.offer(mean_return, trainer.iteration, trainer.env_steps, policy)
    if keep_dir is not None:  # a resume re-trains the iterations after its checkpoint and rewrites the same bytes
        keep_dir.mkdir(exist_ok=True)
        atomic_write_bytes(keep_dir / validated_agent_name(trainer.iteration), policy)
    seconds = time.perf_counter() - tick
    trainer.wall_seconds += seconds
    return dict(zip(VALIDATION_COLUMNS, (mean_return, trainer.selection.best_return,
                                         trainer.selection.best_iteration, seconds)))


def delivered_agent_line(run_dir: str | os.PathLike) -> str | None:
    """What a finished run's agent.onnx is, when validation chose it (docs/DESIGN.md decision 12); else None."""
    try:
        selection = json.loads((Path(run_dir) / "policy.json").read_text()).get("selection")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    if not selection:
        return None
    return (f"agent.onnx is the agent of iteration {selection['best_iteration']:,} ({selection['best_env_steps']:,} "
            f"env steps), the best on the validation sub-grid (mean return {selection['best_return']:.0f}); the last "
            f"iterate is {selection['last_agent']}")


def _save(trainer: Trainer, run_dir: Path, rows: list[dict], writer: ScalarWriter) -> None:
    """The checkpoint, then the policies of the same iteration (an interrupted run can be evaluated), then the
    TensorBoard scalars so far handed to the disk (docs/RUN_DIR.md gives the order and why it is safe)."""
    save_checkpoint(trainer, run_dir, rows)
    export_policies(trainer, run_dir)
    writer.flush()


def _interrupted(config: TrainConfig, run_dir: Path, iteration: int, env_steps: int, signum: int,
                 finished: bool) -> Interrupted:
    """What an interrupted `_train` raises: where the run is and the command that goes on with it."""
    if finished:
        where = f"{run_dir} finished ({iteration:,} iterations, {env_steps:,} env steps)"
        return Interrupted(f"interrupted by {signal_name(signum)} as the run finished: {where}", signum, where)
    where = (f"{run_dir} is saved at iteration {iteration:,} of {config.num_iterations:,} ({env_steps:,} env steps: "
             "checkpoint, policies and metrics)")
    return Interrupted(f"interrupted by {signal_name(signum)}: {where}; continue it with "
                       f"`rap train --resume {shlex.quote(str(run_dir))}`", signum, where)


def _train(trainer: Trainer, run_dir: Path, rows: list[dict], progress: bool,
           log: Callable[[str], None] | None = None) -> Path:
    """Train to the config's budget, writing metrics every iteration and a checkpoint with the policies every
    `checkpoint_every`; done.json at the end. SIGINT or SIGTERM finishes the iteration in progress, saves it and
    raises `Interrupted` (docs/RUN_DIR.md, "Interrupting a run")."""
    config = trainer.config
    if log is not None:
        log(budget_line(config, trainer.iteration))
    pause_after = _pause_iteration(run_dir)
    warned_low_std = False  # once a session
    record_session(run_dir, trainer.iteration)  # the versions and machine this session trains with
    metrics_path = run_dir / "metrics.csv"
    atomic_write_text(metrics_path, metrics_csv(rows))
    columns = metrics_columns(rows) or None
    # TensorBoard scalars (docs/RUN_DIR.md): `tensorboard --logdir <run or study dir>` plots them
    writer = ScalarWriter(run_dir / "tensorboard")
    bar = progress_bar(total=config.num_iterations * config.samples_per_iteration, initial=trainer.env_steps,
               unit="step", unit_scale=True, dynamic_ncols=True, disable=not progress,
               desc=f"{config.robot} {config.method}{config.num_adversaries if config.method == 'rap' else ''}"
                    f"{' force' if config.adversary_kind == 'force' else ''}")
    saved = trainer.iteration  # the iteration the checkpoint on disk holds (0: none yet, or a restart)
    # the agent's validation (rap.train.validation); a frozen agent (the attack's) is not the run's to deliver
    validator = Validator(config) if config.validation_every and trainer.frozen_agent is None else None
    keep_dir = run_dir / VALIDATED_DIR if validator is not None and config.validation_keep_agents else None
    stop = StopSignals("the run stops at the end of the iteration in progress, once its checkpoint and policies "
                       "are saved (a second signal does not stop it sooner; SIGKILL does, and keeps the last "
                       "checkpoint)")
    with stop:
        try:
            while trainer.iteration < config.num_iterations:
                row = trainer.iterate()
                if validator is not None:  # every row has the columns, so that the header never changes
                    due = trainer.iteration % config.validation_every == 0 or trainer.iteration == config.num_iterations
                    row.update(validate_agent(trainer, validator, keep_dir) if due else NOT_VALIDATED)
                rows.append(row)
                if columns is not None and not set(row) <= set(columns):  # new columns: the header takes them first
                    columns = metrics_columns(rows)
                    atomic_write_text(metrics_path, metrics_csv(rows))
                else:
                    columns = columns or list(row)
                    append_metrics_row(metrics_path, row, write_header=len(rows) == 1, columns=columns)
                writer.add_scalars(row["env_steps"], {key: value for key, value in row.items()
                                                      if key not in ("iteration", "env_steps")})
                if trainer.iteration % config.checkpoint_every == 0 or trainer.iteration == config.num_iterations:
                    _save(trainer, run_dir, rows, writer)
                    saved = trainer.iteration
                bar.update(config.samples_per_iteration)
                bar.set_postfix(sps=f"{row['steps_per_second']:.0f}", ret=f"{row['episode_return_mean']:.0f}")
                if not warned_low_std and row.get("agent_std", np.inf) < LOW_STD_WARNING:
                    warned_low_std = True
                    bar.write(low_std_warning(row), file=sys.stderr)
                if trainer.iteration == pause_after:
                    _pause_for_test()
                if stop.signum is not None:  # the iteration is complete: save it (if not just saved) and stop
                    if saved != trainer.iteration:
                        _save(trainer, run_dir, rows, writer)
                        saved = trainer.iteration
                    break
        finally:
            bar.close()
            writer.close()
            trainer.close()
            if validator is not None:
                validator.close()
        finished = trainer.iteration >= config.num_iterations
        if finished:
            export_policies(trainer, run_dir)
            atomic_write_text(run_dir / "done.json", json.dumps(
                {"iterations": trainer.iteration, "env_steps": trainer.env_steps,
                 "wall_seconds": trainer.wall_seconds}, indent=2))
    if stop.signum is not None:  # raised once the handlers are back: a signal now acts as it usually does
        raise _interrupted(config, run_dir, trainer.iteration, trainer.env_steps, stop.signum, finished)
    return run_dir


def start_run(config: TrainConfig, out_dir: str | os.PathLike, progress: bool = True, *,
              log: Callable[[str], None] | None = None,
              before_training: Callable[[Path], None] | None = None) -> Path:
    """Create `out_dir` (it must not exist, or be empty), write `config.json`, train, export. `log`, when given,
    gets one line before training starts (`budget_line`); `before_training`, when given, is called with the run
    directory once config.json is in it, before the first iteration (a study marks its run's checkpoint for git
    there, docs/STUDY_DIR.md)."""
    run_dir = Path(out_dir)
    check_output_dir(run_dir)
    if run_dir.exists() and any(run_dir.iterdir()):
        # --resume only helps where there is a run to continue (read_config needs its config.json)
        if (run_dir / "config.json").exists():
            raise FileExistsError(f"{run_dir} already exists; continue it with `rap train --resume {run_dir}` "
                                  "or choose another --out")
        raise FileExistsError(f"{run_dir} already exists and holds files but no rap run (no config.json); "
                              "choose another --out, a new or empty folder")
    trainer = Trainer(config)  # everything the run needs is built, and so checked, before anything is created
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / "config.json", config.to_json())
        if before_training is not None:
            before_training(run_dir)
    except BaseException:
        trainer.close()
        raise
    return _train(trainer, run_dir, [], progress, log)


def read_config(run_dir: Path) -> TrainConfig:
    path = run_dir / "config.json"
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run directory at {run_dir}; give the --out of an earlier `rap train`")
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a rap run (no config.json)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserError(f"{path} is not valid JSON ({error.msg} at line {error.lineno}); the run cannot be "
                        "resumed") from error
    if not isinstance(data, dict):
        raise UserError(f"{path} does not hold a run config (a JSON object)")
    return config_from_dict(data)


def _done(run_dir: Path) -> dict | None:
    """done.json's content, or None when the run has not finished (or the file is unreadable)."""
    try:
        done = json.loads((run_dir / "done.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return done if isinstance(done, dict) and isinstance(done.get("iterations"), int) else None


def _metrics_rows(run_dir: Path) -> int:
    try:
        lines = [line for line in (run_dir / "metrics.csv").read_text().splitlines() if line.strip()]
    except OSError:
        return 0
    return max(len(lines) - 1, 0)


def _refuse_a_lost_checkpoint(run_dir: Path, config: TrainConfig) -> None:
    """A run without checkpoint.npz may start over only if it never got past its first checkpoint: killed during
    iteration 1 (no metrics.csv, or an empty one), or before the first checkpoint was written. Anything else lost
    its checkpoint, and starting over would replace its metrics; a finished run is told apart, since a study
    deletes the checkpoints of its finished runs on purpose (docs/STUDY_DIR.md)."""
    first_checkpoint = min(config.checkpoint_every, config.num_iterations)
    rows = _metrics_rows(run_dir)
    written_after_a_checkpoint = [name for name in ("done.json", "checkpoint.json", "policy.json", "agent.onnx")
                                  if (run_dir / name).exists()]
    if _done(run_dir) is not None:
        raise UserError(f"{run_dir / CHECKPOINT} is missing and the run is finished (a study deletes its runs' "
                        "checkpoints once they are trained and evaluated, docs/STUDY_DIR.md), so it cannot be resumed "
                        "or extended; its policies, metrics and evaluations stay usable. To train longer, train anew: "
                        "delete the directory (or choose another --out)")
    if rows > first_checkpoint or written_after_a_checkpoint:
        raise UserError(f"{run_dir / CHECKPOINT} is missing, but the run got past its first checkpoint ({rows} "
                        "iterations in metrics.csv), so it cannot be resumed; to start over, delete the directory "
                        "(or choose another --out)")


def _with_budget(run_dir: Path, config: TrainConfig, total_steps: int | None, trained_iterations: int) -> TrainConfig:
    """The run's config with `total_steps` as its budget (extending or shortening it), refused below the env steps
    already trained."""
    if total_steps is None or total_steps == config.total_steps:
        return config
    trained = trained_iterations * config.samples_per_iteration
    if isinstance(total_steps, int) and not isinstance(total_steps, bool) and total_steps < trained:
        raise UserError(f"{run_dir} has trained {trained:,} env steps ({trained_iterations:,} iterations) already; "
                        f"--total-steps can extend a run, not undo training: give --total-steps {trained} or more")
    return dataclasses.replace(config, total_steps=total_steps)


def finished_env_steps(run_dir: str | os.PathLike, total_steps: int | None = None) -> int | None:
    """The env steps of a finished run that `resume_run(run_dir, total_steps=...)` would leave as it is: done.json
    covers the run's budget (or `total_steps`, when given); None when it would train."""
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    done = _done(run_dir)
    if done is None:
        return None
    config = _with_budget(run_dir, config, total_steps, done["iterations"])
    return int(done.get("env_steps", 0)) if done["iterations"] >= config.num_iterations else None


def resume_run(run_dir: str | os.PathLike, progress: bool = True, *, total_steps: int | None = None,
               log: Callable[[str], None] | None = None) -> Path:
    """Continue a run from its last checkpoint (from scratch if it was killed before the first one).

    With `total_steps`, the run's budget becomes that many env steps first (config.json is rewritten, and a
    finished run's done.json removed until it finishes again): a finished run is extended, an unfinished one
    continues to the new budget. It may not be less than the env steps already trained. A finished run that is
    not extended is left as it is (its policies are re-exported if they are missing). `log` gets one line before
    training starts (`budget_line`).
    """
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    state = load_checkpoint(run_dir)  # fails before anything is touched when the checkpoint is corrupt
    if state is None:
        _refuse_a_lost_checkpoint(run_dir, config)
    trained_iterations = int(state["meta"]["iteration"]) if state is not None else 0
    budget = _with_budget(run_dir, config, total_steps, trained_iterations)
    if finished_env_steps(run_dir, total_steps) is not None:
        if not (run_dir / "agent.onnx").exists() or not (run_dir / "policy.json").exists():
            trainer = Trainer(config)
            restore(trainer, state)
            trainer.close()
            export_policies(trainer, run_dir)
        return run_dir
    trainer = Trainer(budget)
    rows = restore(trainer, state) if state is not None else []
    if budget != config:
        atomic_write_text(run_dir / "config.json", budget.to_json())
        (run_dir / "done.json").unlink(missing_ok=True)  # finished again when the new budget is trained
    return _train(trainer, run_dir, rows, progress, log)


def read_metrics(run_dir: str | os.PathLike) -> list[dict]:
    """metrics.csv as a list of dicts of floats (for tests and reports)."""
    with open(Path(run_dir) / "metrics.csv", newline="") as handle:
        return [{k: float(v) if v not in ("", "nan") else np.nan for k, v in row.items()}
                for row in csv.DictReader(handle)]
