"""Progress bars print no carriage returns or escape codes off a terminal (rap.util.progress)."""

import io
import subprocess
import sys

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
