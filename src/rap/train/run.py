"""A training run as a directory (DESIGN decision 6, docs/RUN_DIR.md): start, checkpoint, resume, export.

Crash safety: every file is written to a temporary name and moved into place (`os.replace` is atomic), so a
run killed at any instant leaves either the old or the new version of each file, never a torn one. The
checkpoint holds the metrics rows it covers, and a resumed run rewrites `metrics.csv` from them: rows written
after the last checkpoint are dropped and redone, so the file never has a gap or a duplicate iteration.
What a resume cannot restore is the middle of the episodes that were running at the kill: the envs start new
episodes (seeded from the run's seed and the iteration), everything else (weights, optimizers, filters, KL
coefficients, reward scale, random streams) continues exactly.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from rap.envs.robots import get_robot
from rap.train.config import TrainConfig, config_from_dict
from rap.train.loop import Trainer
from rap.util.files import atomic_write_bytes, atomic_write_text
from rap.util.tensorboard import ScalarWriter

__all__ = ["export_policies", "resume_run", "start_run"]

CHECKPOINT_FORMAT = "rap-checkpoint/2"  # /1 was a torch.save pickle (before the compiled core)
CHECKPOINT = "checkpoint.npz"
POLICY_FORMAT = "rap-policy/1"


# ------------------------------------------------------------------------------------------------ files
def metrics_csv(rows: list[dict]) -> str:
    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buffer.getvalue()


def append_metrics_row(path: Path, row: dict, write_header: bool) -> None:
    """Append one row and flush it to disk (a torn last line is dropped on resume by the rewrite)."""
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(row), lineterminator="\n")
        if write_header:
            writer.writeheader()
        writer.writerow(row)
        handle.flush()
        os.fsync(handle.fileno())


# ------------------------------------------------------------------------------------------ checkpoints
def save_checkpoint(trainer: Trainer, run_dir: Path, rows: list[dict]) -> None:
    """Everything needed to continue, in one `.npz`: named arrays plus one JSON string, so loading it runs no
    pickle (`numpy.load(..., allow_pickle=False)`)."""
    arrays = {f"agent/{name}": value for name, value in trainer.agent.state_arrays().items()}
    if trainer.adversaries is not None:
        arrays.update({f"adversaries/{name}": value for name, value in trainer.adversaries.state_arrays().items()})
    if trainer.reward_scaler is not None:
        arrays.update({f"reward_scaler/{name}": value
                       for name, value in trainer.reward_scaler.state_arrays().items()})
    arrays["rollout_key"] = np.asarray(trainer.key)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "iteration": trainer.iteration,
        "env_steps": trainer.env_steps,
        "wall_seconds": trainer.wall_seconds,
        "episodes_finished": trainer.episodes_finished,
        "rng": trainer.rng.bit_generator.state,
        "recent_returns": list(trainer.recent_returns),
        "recent_lengths": list(trainer.recent_lengths),
        "metrics": [{key: _plain(value) for key, value in row.items()} for row in rows],
    }
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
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
            raise ValueError(f"{run_dir} holds a checkpoint.pt from an older rap (PyTorch); this version cannot "
                             "resume it. Evaluate its exported policies, or retrain with another --out")
        return None
    try:
        with np.load(path, allow_pickle=False) as archive:
            state = {name: archive[name] for name in archive.files}
        meta = json.loads(str(state.pop("meta")))
    except Exception as error:  # a damaged archive can fail in zipfile, numpy or json with many error types
        raise ValueError(f"{path} is corrupt ({type(error).__name__}); it cannot be resumed. Start a new run "
                         "with another --out, or restore the file") from error
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a rap checkpoint (format {CHECKPOINT_FORMAT} expected)")
    state["meta"] = meta
    return state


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
        trainer.key = np.asarray(state["rollout_key"], dtype=np.uint32)
        trainer.rng.bit_generator.state = meta["rng"]
    except (KeyError, ValueError) as error:
        raise ValueError(f"the checkpoint does not fit this run's config ({error}); was config.json edited?") \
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
    """`agent.onnx`, `adversary_<k>.onnx` and `policy.json` (the contract in docs/RUN_DIR.md)."""
    config = trainer.config
    robot = get_robot(config.robot)
    trainer.agent.export(0, str(run_dir / "agent.onnx"), action_bound=1.0)
    adversary_files = []
    for k in range(config.num_adversaries):
        name = f"adversary_{k}.onnx"
        trainer.adversaries.export(k, str(run_dir / name), action_bound=config.resolved_adversary_strength)
        adversary_files.append(name)
    layout = [[f"qpos[{robot.qpos_skip}:]", trainer.sim.nq - robot.qpos_skip],
              ["qvel" + (f" (clipped to +-{robot.qvel_clip:g})" if robot.qvel_clip else ""), trainer.sim.nv]]
    if config.observe_previous_action:
        layout.append(["previous perturbed action", trainer.action_dim])
    policy = {
        "format": POLICY_FORMAT, "robot": robot.name, "gymnasium_id": robot.gymnasium_id,
        "obs_dim": trainer.obs_dim, "action_dim": trainer.action_dim, "observation_layout": layout,
        "observe_previous_action": config.observe_previous_action, "action_bound": 1.0, "agent": "agent.onnx",
        "adversary_strength": config.resolved_adversary_strength, "adversaries": adversary_files,
        "method": config.method, "num_adversaries": config.num_adversaries,
        "domain_randomization": config.domain_randomization, "friction_range": config.friction_range,
        "seed": config.seed, "env_steps": trainer.env_steps,
    }
    atomic_write_text(run_dir / "policy.json", json.dumps(policy, indent=2))


# -------------------------------------------------------------------------------------------------- runs
def _train(trainer: Trainer, run_dir: Path, rows: list[dict], progress: bool) -> Path:
    config = trainer.config
    metrics_path = run_dir / "metrics.csv"
    atomic_write_text(metrics_path, metrics_csv(rows))
    # TensorBoard scalars (docs/RUN_DIR.md): `tensorboard --logdir <run or study dir>` plots them
    writer = ScalarWriter(run_dir / "tensorboard")
    bar = tqdm(total=config.num_iterations * config.samples_per_iteration, initial=trainer.env_steps,
               unit="step", unit_scale=True, dynamic_ncols=True, disable=not progress,
               desc=f"{config.robot} {config.method}{config.num_adversaries if config.method == 'rap' else ''}")
    try:
        while trainer.iteration < config.num_iterations:
            row = trainer.iterate()
            rows.append(row)
            append_metrics_row(metrics_path, row, write_header=len(rows) == 1)
            writer.add_scalars(row["env_steps"], {key: value for key, value in row.items()
                                                  if key not in ("iteration", "env_steps")})
            if trainer.iteration % config.checkpoint_every == 0 or trainer.iteration == config.num_iterations:
                save_checkpoint(trainer, run_dir, rows)
                export_policies(trainer, run_dir)  # an interrupted run can still be evaluated (docs/RUN_DIR.md)
            bar.update(config.samples_per_iteration)
            bar.set_postfix(sps=f"{row['steps_per_second']:.0f}", ret=f"{row['episode_return_mean']:.0f}")
    finally:
        bar.close()
        writer.close()
        trainer.close()
    export_policies(trainer, run_dir)
    atomic_write_text(run_dir / "done.json", json.dumps(
        {"iterations": trainer.iteration, "env_steps": trainer.env_steps,
         "wall_seconds": trainer.wall_seconds}, indent=2))
    return run_dir


def start_run(config: TrainConfig, out_dir: str | os.PathLike, progress: bool = True) -> Path:
    """Create `out_dir` (it must not exist, or be empty), write `config.json`, train, export."""
    run_dir = Path(out_dir)
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise FileExistsError(f"{run_dir} already exists; continue it with `rap train --resume {run_dir}` "
                              "or choose another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.json", config.to_json())
    return _train(Trainer(config), run_dir, [], progress)


def read_config(run_dir: Path) -> TrainConfig:
    path = run_dir / "config.json"
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run directory at {run_dir}; give the --out of an earlier `rap train`")
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a rap run (no config.json)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON ({error.msg} at line {error.lineno}); the run cannot be "
                         "resumed") from error
    if not isinstance(data, dict):
        raise ValueError(f"{path} does not hold a run config (a JSON object)")
    return config_from_dict(data)


def resume_run(run_dir: str | os.PathLike, progress: bool = True) -> Path:
    """Continue a run from its last checkpoint (from scratch if it was killed before the first one)."""
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    state = load_checkpoint(run_dir)  # fails before anything is touched when the checkpoint is corrupt
    finished = state is not None and state["meta"]["iteration"] >= config.num_iterations
    if (run_dir / "done.json").exists() and finished:
        if not (run_dir / "agent.onnx").exists() or not (run_dir / "policy.json").exists():
            trainer = Trainer(config)
            restore(trainer, state)
            trainer.close()
            export_policies(trainer, run_dir)
        return run_dir
    trainer = Trainer(config)
    rows = restore(trainer, state) if state is not None else []
    return _train(trainer, run_dir, rows, progress)


def read_metrics(run_dir: str | os.PathLike) -> list[dict]:
    """metrics.csv as a list of dicts of floats (for tests and reports)."""
    with open(Path(run_dir) / "metrics.csv", newline="") as handle:
        return [{k: float(v) if v not in ("", "nan") else np.nan for k, v in row.items()}
                for row in csv.DictReader(handle)]
