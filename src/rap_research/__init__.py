"""rap_research: the research tool, one command for the learning experiments on rap (`python -m rap_research`).

It stands above every layer of rap (docs/ARCHITECTURE.md) and may import any of them; nothing in rap imports it
(tests/test_research.py checks both), so rap's own package stays what a user installs it for.

| subcommand | question | replaces (the scripts of `benchmarks/` at 14af10d) |
| --- | --- | --- |
| `ladder` | does a configuration gain from budget? its delivered agents' measures at several budgets | `budget_ladder.py` and `learning.py` |
| `summary` | a ladder folder's rungs over its seeds | the end of `budget_ladder.py` |
| `compare` | two ladders at one rung, paired seed by seed | `compare_ladders.py` |
| `draws` | how much of a ladder's change is the evaluation's own draw? | `rung_draws.py` |
| `choose` | which rule should choose the delivered agent? | `choose_validated.py` |
| `curve` | how do a ladder's own iterates move with budget? | `validation_curve.py` |
| `nudge` | how much of a validation's noise no seed removes | `validation_noise.py` |
| `gain` | does an agent expect weaker actuators than the robot has? | `gain_probe.py` |
| `study-curves` | several studies' training curves on one figure | `preset_curves.py` |
| `bands` | each seed's holdouts beside the paper's bands | `holdout_bands.py` |

One evaluation path (`rap_research.evaluate`) scores every agent, and one cache (`rap_research.cache`) keeps
the figures beside the runs they describe. `python -m rap_research SUBCOMMAND --help` says how to run each.
"""
