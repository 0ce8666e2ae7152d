"""Parameter sweeps: a grid over scenarios, generated batteries, seeds and parameter keys.

`zenswarm sweep SWEEP.toml --out DIR` (`zenswarm.commands.sweep`). The parts:

* `zenswarm.sweep.plan`: the sweep file (a validated msgspec struct), grid keys checked up front,
  and the resolved plan (one `Run` per scene × seed × grid point); the seam for `[comm]` keys.
* `zenswarm.sweep.execute`: running the plan: stacked fleets of the batched engine over a spawn
  process pool (`runtime = "engine"`), or one `zenswarm launch` after the other (`"launch"`);
  results appended to `DIR/results.csv` as runs finish, so a rerun skips what is there.
* `zenswarm.sweep.figures`: the figures from `results.csv` (matplotlib, Agg, imported on call).
"""
