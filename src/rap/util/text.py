"""Words every layer writes the same way: numbers with their nouns ("1 seed", "3 seeds"), as report text and
command output write them, and how an evaluation chose its actions, as every summary line, table and figure
names it.

    >>> counted(1, "seed"), counted(3, "seed"), counted(0, "episode"), counted(2, "matrix", "matrices")
    ('1 seed', '3 seeds', '0 episodes', '2 matrices')
    >>> counted(2420, "episode")
    '2,420 episodes'
    >>> action_mode(True), action_mode(False)
    ('sampled actions', 'deterministic actions')
"""

from __future__ import annotations

__all__ = ["action_mode", "counted"]


def counted(number: int, noun: str, plural: str | None = None) -> str:
    """`number` (with thousands separators) and `noun`, plural unless the number is 1 (`plural`: the plural form
    where it is not `noun + "s"`)."""
    number = int(number)
    return f"{number:,} {noun if number == 1 else (plural or noun + 's')}"


def action_mode(stochastic: bool) -> str:
    """How an evaluation chose its actions: sampled from the policy's distribution (rap's default, as the
    paper's rollouts, REFERENCE 5) or its deterministic mean action (`--deterministic`)."""
    return "sampled actions" if stochastic else "deterministic actions"
