"""Progress bars print no carriage returns or escape codes off a terminal (rap.util.progress)."""

import io
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd

from click.testing import CliRunner
from tqdm import tqdm

from eval_helpers import make_run_dir
from rap.cli.main import cli
from rap.util.progress import LineProgress, progress_bar

CONTROL = ("\r", "\x1b")


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_a_bar_is_a_few_plain_lines():
    stream = io.StringIO()
    with progress_bar(total=1000, desc="train", unit="step", unit_scale=True, dynamic_ncols=True, position=1,
                      file=stream) as bar:
        for _ in range(100):
            bar.update(10)
            bar.set_postfix(ret="12")
        tqdm.write("a log line", file=stream)
    text = stream.getvalue()
    assert not any(code in text for code in CONTROL), repr(text)
    lines = text.splitlines()
    assert lines[0].startswith("train:   0%") and lines[-1].startswith("train: 100%") and "a log line" in lines
    assert len(lines) == 3  # start, the log line, end: no line per update within the interval


def test_a_bar_that_does_not_stay_prints_no_closing_line():
    stream = io.StringIO()
    with progress_bar(total=3, desc="attack", leave=False, file=stream) as bar:
        bar.update(3)
    assert stream.getvalue() == "attack:   0%|          | 0/3 [00:00<?, ?it/s]\n"


def test_on_a_terminal_it_is_tqdm_itself():
    bar = progress_bar(total=3, file=Terminal())
    assert type(bar) is tqdm
    bar.close()
    assert isinstance(progress_bar(total=3, file=io.StringIO(), disable=True), tqdm)
    assert isinstance(progress_bar(total=3, file=io.StringIO()), LineProgress)


def test_rap_simulate_into_a_pipe():
    result = subprocess.run([sys.executable, "-m", "rap.cli.main", "simulate", "--env", "hopper", "--num-envs", "2",
                             "--steps", "5"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stderr.startswith("hopper x2:") and not any(code in result.stderr for code in CONTROL)


def test_rap_eval_into_captured_stderr(tmp_path):
    run = make_run_dir(tmp_path, agent_constant=1.0)
    result = CliRunner().invoke(cli, ["eval", run, "--suite", "nominal", "--episodes", "2"])
    assert result.exit_code == 0, result.output
    assert "run nominal:" in result.stderr and not any(code in result.stderr for code in CONTROL)


def test_a_finished_bar_is_one_line_even_when_its_last_update_is_due_a_line():
    """As `rap train` drives its bar: update, then set_postfix, each iteration; with no rate limit every update
    prints, and the last one must leave the finished state to the closing line alone."""
    stream = io.StringIO()
    bar = LineProgress(total=4, desc="train", file=stream, line_interval=0.0)
    for iteration in range(4):
        bar.update(1)
        bar.set_postfix(ret=str(iteration))
    bar.close()
    lines = stream.getvalue().splitlines()
    assert [line for line in lines if line.startswith("train: 100%")] == [lines[-1]], lines
    assert lines[-1].endswith("ret=3]"), lines[-1]  # the closing line has the final postfix


def test_an_evaluation_bar_keeps_its_total_while_episodes_end_early(tmp_path):
    """A falling agent ends its episodes long before the time limit; the bar's total (every env's time limit)
    stays what it said at the start, and the bar ends at it, in one final line."""
    run = make_run_dir(tmp_path, agent_constant=1.0)
    result = CliRunner().invoke(cli, ["eval", run, "--suite", "nominal", "--episodes", "2"])
    assert result.exit_code == 0, result.output
    bar_lines = [line for line in result.stderr.splitlines() if line.startswith("run nominal:")]
    counts = [re.search(r"\| *([\d.]+k?)/([\d.]+k?) ", line).groups() for line in bar_lines]
    assert len({total for _, total in counts}) == 1, bar_lines
    assert counts[-1][0] == counts[-1][1] and len([line for line in bar_lines if "100%" in line]) == 1, bar_lines
    assert pd.read_csv(Path(run) / "eval" / "nominal.csv")["length"].max() < 1000 / 2, "episodes must end early"
