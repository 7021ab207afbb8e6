"""The `rap` command run in-process (click's CliRunner), and the one-line error every bad input must give."""

from click.testing import CliRunner

from rap.cli.main import cli


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_line_error(result) -> str:
    """The single `rap: error: ...` line of a refused command (exit code 2); fails the test otherwise."""
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rap: error: "), result.stderr
    return lines[0]
