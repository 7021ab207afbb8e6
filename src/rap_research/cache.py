"""The research tool's one cache: JSON files beside the runs they describe, read and written here only.

Every figure a subcommand computes is kept where it was computed, so that a second command (or another process
working on other seeds of the same folder) reads it instead of evaluating again. Each file keeps the layout
it has always had, so that the files committed under results/budget-ladder/ stay readable and a re-run writes
no spurious diff:

| file | written by | layout |
| --- | --- | --- |
| `<ladder>/seed<k>/ladder.json` | `ladder` | {budget: {measure: value, ...}}: the rungs measured so far (`rap_research.ladder`) |
| `<ladder>/summary.json` | `ladder`, `summary` | {"settings", "episodes", "budgets": {budget: per-seed lists}} |
| `<ladder>/seed<k>/rung_draws.json` | `draws` | {agent key: {eval seed: {measure: value}}} (`agent_key`) |
| `<ladder>/seed<k>/validated_scores.json` | `choose` | {kept agent file: {rule: mean validation return}} |
| `<ladder>/seed<k>/validated_tests.json` | `choose` | {kept agent file: {measure: value}}, the ladders' test of it |

Writes are atomic (`rap.util.files`), so a killed command leaves the old file or the new one.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from rap.util.errors import UserError
from rap.util.files import atomic_write_text

__all__ = ["DRAWS", "LADDER", "SCORES", "SUMMARY", "TESTS", "CacheFile", "agent_key"]


@dataclass(frozen=True)
class CacheFile:
    """One kind of cache file: its name in its folder and the JSON layout it has always been written in."""

    name: str
    indent: int
    sort_keys: bool = False
    final_newline: bool = False

    def path(self, folder: Path) -> Path:
        return Path(folder) / self.name

    def read(self, folder: Path) -> dict:
        """The file's object, or {} when there is none yet; a damaged file is a UserError naming it (nothing is
        overwritten: the user decides whether to delete it)."""
        path = self.path(folder)
        if not path.exists():
            return {}
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise UserError(f"{path} is not readable JSON ({error}); delete it to compute it again") from error
        if not isinstance(data, dict):
            raise UserError(f"{path} holds {type(data).__name__}, not a JSON object; delete it to compute it again")
        return data

    def write(self, folder: Path, data: dict) -> None:
        text = json.dumps(data, indent=self.indent, sort_keys=self.sort_keys)
        atomic_write_text(self.path(folder), text + ("\n" if self.final_newline else ""))


LADDER = CacheFile("ladder.json", indent=2)
SUMMARY = CacheFile("summary.json", indent=2)
DRAWS = CacheFile("rung_draws.json", indent=1, sort_keys=True, final_newline=True)
SCORES = CacheFile("validated_scores.json", indent=1)
TESTS = CacheFile("validated_tests.json", indent=1)


def agent_key(path: Path, episodes: int) -> str:
    """An agent's entry in `DRAWS`: its file's content (two rungs holding the same agent share it) and the
    episodes per setting it was evaluated with."""
    return f"{hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]}-{episodes}ep"
