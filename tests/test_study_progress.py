"""The study's env-steps bar: a resumed study starts at what is already trained, so tqdm's rate counts this process."""

from __future__ import annotations

from pathlib import Path

from rap.experiments.progress import StudyProgress


def _write_metrics(run_dir: Path, *env_steps: int) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{i},{steps}\n" for i, steps in enumerate(env_steps, start=1))
    (run_dir / "metrics.csv").write_text("iteration,env_steps\n" + rows)


def test_a_resumed_study_starts_its_bar_at_the_trained_steps(tmp_path, capsys):
    finished, resumed, fresh = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    _write_metrics(resumed, 100, 300)
    finished.mkdir()
    bars = StudyProgress({finished: 1000, resumed: 1000, fresh: 1000}, finished={finished}, desc="s")
    with bars:
        assert bars.steps_bar.initial == bars.steps_bar.n == 1300
        _write_metrics(resumed, 100, 300, 500)
        _write_metrics(fresh, 64)
        bars._refresh_steps()
        state = bars.steps_bar.format_dict
        # tqdm's mean rate is (n - initial) / elapsed: only the 264 steps trained since the start count
        assert state["n"] - state["initial"] == 200 + 64
    assert "1.56k/3.00k" in capsys.readouterr().err


def test_a_run_past_its_total_counts_as_its_total(tmp_path):
    run = tmp_path / "a"
    _write_metrics(run, 2048)  # an iteration's samples may overshoot the budget
    bars = StudyProgress({run: 1000}, finished=set(), desc="s", disable=True)
    with bars:
        assert bars.steps_bar.n == 1000
