"""Analysis of recorded runs: order parameters and fitness, run metrics, figures, run folders.

* `analysis.fitness` – docs/spec/model.md §4 order parameters, transfer functions, fitness (numpy).
* `analysis.separation` – inter-/intra-swarm minima, violations and safety penalties (numpy).
* `analysis.metrics` – `run_metrics(traj)` of a whole run, pairwise distances for figures (numpy).
* `analysis.running_metrics` – `RunningMetrics`, the same metrics one tick at a time (numpy).
* `analysis.battery_run` – a battery of scenarios in parallel, its table and summary.
* `analysis.outputs` – `write_outputs`, `read_trajectory`, `render_report` (imports matplotlib lazily).
* `analysis.plots` – the two figures; imports matplotlib at module level.

Importing this package does not import matplotlib.
"""
