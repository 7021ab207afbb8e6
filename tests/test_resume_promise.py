"""What a resume promises, pinned on whole run directories (docs/RUN_DIR.md, "What a resume continues, and what
it starts anew").

Four runs of one tiny config (4 iterations, checkpoints at 2 and 4), through `start_run` and `resume_run`:
`straight` trains uninterrupted; `resumed` and `again` get a SIGINT as iteration 2 ends (the real stop path: the
run saves the iteration's checkpoint, stops and raises `Interrupted`) and are resumed; `restarted` trains
uninterrupted but starts new episodes after iteration 2, seeded as the resume seeds them. The promise:

- up to the checkpoint, an interrupted run is the uninterrupted one: the checkpoint of iteration 2 holds the
  same arrays (weights, Adam moments, filters, KL coefficients, reward scaler, sampler) and the same counters,
  generator states and metrics rows, timings aside;
- a resume is repeatable: two runs stopped at the same point and resumed end with the same metrics, checkpoint,
  policies and policy.json;
- it is not the uninterrupted run: the resume starts new episodes, so iteration 3 already differs; and the new
  episodes are the only difference: the uninterrupted run with its episodes restarted at iteration 2, seeded as
  the resume seeded them, ends exactly where the resumed runs end.

test_train.py checks the trainer-level pieces (a resume from a saved checkpoint repeats itself; the action-noise
state is what it draws from) and test_state_and_truncation.py every leaf of one checkpoint round trip; this file
checks the run directory a user gets, against the uninterrupted run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal

import numpy as np
import pytest

import rap.train.run as run_module
from rap.train.config import make_config
from rap.train.loop import Trainer
from rap.train.run import load_checkpoint, read_metrics, resume_run, start_run
from rap.util.interrupts import Interrupted

CONFIG = make_config("hopper", num_adversaries=2, total_steps=4 * 16 * 4, seed=0, num_envs=4, rollout_len=16,
                     physics_threads=1, checkpoint_every=2)
STOP_AFTER = 2  # a checkpoint iteration


def timing(column: str) -> bool:
    return column.endswith("_seconds") or column == "steps_per_second"


def learned(row: dict) -> dict:
    return {k: v for k, v in row.items() if not timing(k)}


def same_rows(a: list[dict], b: list[dict]) -> bool:
    def same(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and np.isnan(x) and np.isnan(y))

    return len(a) == len(b) and all(learned(x).keys() == learned(y).keys()
                                    and all(same(x[k], y[k]) for k in learned(x)) for x, y in zip(a, b))


def same_checkpoint(a: dict, b: dict) -> list[str]:
    """The names of the arrays and meta fields in which two checkpoints differ, timings aside."""
    differ = sorted(set(a) ^ set(b))
    differ += [name for name in set(a) & set(b) - {"meta"} if not np.array_equal(a[name], b[name], equal_nan=True)]
    meta_a, meta_b = a["meta"], b["meta"]
    differ += [f"meta.{key}" for key in sorted(set(meta_a) | set(meta_b))
               if key not in ("wall_seconds", "metrics") and meta_a.get(key) != meta_b.get(key)]
    if not same_rows(meta_a["metrics"], meta_b["metrics"]):
        differ.append("meta.metrics")
    return differ


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The four runs' directories, each checkpoint they wrote (by iteration) and the seed each resume started its
    new episodes with."""
    root = tmp_path_factory.mktemp("resume")
    saved: dict[str, dict[int, dict]] = {}
    restart_seeds: dict[str, int] = {}
    current = {"name": None, "stop": False, "restart_seed": None}
    original_iterate, original_save, original_restart = (Trainer.iterate, run_module.save_checkpoint,
                                                         Trainer.restart_episodes)

    def iterate(self):
        row = original_iterate(self)
        if self.iteration == STOP_AFTER and current["stop"]:
            current["stop"] = False
            os.kill(os.getpid(), signal.SIGINT)  # `_train` finishes the iteration, saves it and stops
        if self.iteration == STOP_AFTER and current["restart_seed"] is not None:
            self.restart_episodes(seed=current["restart_seed"])
        return row

    def save_checkpoint(trainer, run_dir, rows):
        original_save(trainer, run_dir, rows)
        copy = root / "saved" / f"{current['name']}-{trainer.iteration}"
        copy.mkdir(parents=True)
        shutil.copy(run_dir / "checkpoint.npz", copy / "checkpoint.npz")
        saved.setdefault(current["name"], {})[trainer.iteration] = load_checkpoint(copy)

    def restart_episodes(self, seed):
        if current["name"] is not None and self.iteration == STOP_AFTER:
            restart_seeds[current["name"]] = seed
        original_restart(self, seed)

    patch = pytest.MonkeyPatch()
    patch.setattr(Trainer, "iterate", iterate)
    patch.setattr(Trainer, "restart_episodes", restart_episodes)
    patch.setattr(run_module, "save_checkpoint", save_checkpoint)
    try:
        current["name"] = "straight"
        start_run(CONFIG, root / "straight", progress=False)
        for name in ("resumed", "again"):
            current.update(name=name, stop=True)
            with pytest.raises(Interrupted):
                start_run(CONFIG, root / name, progress=False)
            assert not (root / name / "done.json").exists()
            assert [row["iteration"] for row in read_metrics(root / name)] == [1, 2]
            resume_run(root / name, progress=False)
        current.update(name="restarted", restart_seed=restart_seeds["resumed"])
        start_run(CONFIG, root / "restarted", progress=False)
    finally:
        patch.undo()
    return root, saved, restart_seeds


def test_an_interrupted_run_equals_the_uninterrupted_one_up_to_its_checkpoint(runs):
    root, saved, _ = runs
    assert sorted(saved["straight"]) == sorted(saved["resumed"]) == [2, 4]
    assert same_checkpoint(saved["straight"][STOP_AFTER], saved["resumed"][STOP_AFTER]) == []
    assert same_rows(read_metrics(root / "resumed")[:STOP_AFTER], read_metrics(root / "straight")[:STOP_AFTER])


def test_a_resume_is_repeatable(runs):
    root, saved, seeds = runs
    assert seeds["resumed"] == seeds["again"]
    assert same_rows(read_metrics(root / "resumed"), read_metrics(root / "again"))
    assert [row["iteration"] for row in read_metrics(root / "resumed")] == [1, 2, 3, 4]
    assert same_checkpoint(saved["resumed"][4], saved["again"][4]) == []
    names = ["agent.onnx", "adversary_0.onnx", "adversary_1.onnx", "policy.json"]
    assert all((root / "resumed" / n).read_bytes() == (root / "again" / n).read_bytes() for n in names)
    assert json.loads((root / "resumed" / "done.json").read_text())["iterations"] == 4


def test_a_resumed_run_differs_from_the_uninterrupted_one_by_its_new_episodes_only(runs):
    root, saved, _ = runs
    straight, resumed = read_metrics(root / "straight"), read_metrics(root / "resumed")
    first_after = STOP_AFTER  # the row of iteration 3
    assert resumed[first_after]["env_steps"] == straight[first_after]["env_steps"]
    for column in ("agent_policy_loss", "agent_value_loss", "adversary_value_loss"):
        assert resumed[first_after][column] != straight[first_after][column], column
    differ = same_checkpoint(saved["straight"][4], saved["resumed"][4])
    assert any(name.startswith("agent/state") for name in differ), differ  # the agent's weights moved apart
    assert "meta.rng" in differ, differ  # the resume drew each env's adversary for its new episode
    # the uninterrupted run whose episodes restart after iteration 2, seeded as the resume seeded them, is the
    # resumed run: rows, final checkpoint and policies
    assert same_rows(read_metrics(root / "restarted"), resumed)
    assert same_checkpoint(saved["restarted"][4], saved["resumed"][4]) == []
    assert (root / "restarted" / "agent.onnx").read_bytes() == (root / "resumed" / "agent.onnx").read_bytes()
