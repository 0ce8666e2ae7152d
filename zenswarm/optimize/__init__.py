"""CMA-ES optimisation of the flight-model parameters (docs/spec/model.md §4.3, and the avoidance rule).

* `space`     — which parameters are optimised, their bounds and the [0, 1] encoding;
* `scenes`    — seeded training and validation scenes (single-swarm §4.3 and multi-swarm encounters);
* `batch`     — the batched evaluator (all candidates × scenes of a generation stacked into one fleet
                per `decide` call, per-row weights and gains);
* `objective` — the fitness of docs/spec/model.md §4.2 plus dominating inter- and intra-swarm safety terms;
* `batched_scoring` — F and the safety terms of many runs in one pass, bit-equal to one run's;
* `config`    — what defines a run (`RunConfig`), its starting parameters and x0;
* `parallel`  — evaluation of (candidate, scene) blocks over a process pool, split by work;
* `checkpoint` — checkpoint/resume and history.jsonl;
* `results`   — the run's outputs: params.toml (CMA-ES mean), best.toml, summary.json, convergence;
* `runner`    — pycma's ask/tell loop;
* `evaluation` — a parameter set (or a run's mean and best candidate) on validation and paper scenes.
"""
