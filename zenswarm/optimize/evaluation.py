"""Evaluate a parameter set on the fixed validation set and/or the four paper scenarios.

Validation: 50 single-swarm (model.md §4.3) + 50 multi-swarm encounter scenes, seed 900000001,
which the optimizer never trains on. Paper: paper-1..4.toml, shipped in the package
(`zenswarm.scenario.packaged_scenario`). The result document gives per set the fitness F, the
objective J (F·G: F times the goal-progress factor, minus the safety terms; see
zenswarm.optimize.objective), the share of scenes without inter-swarm violations, the worst
inter-swarm distance, and the intra-swarm (A2: same swarm, t ≥ 20 s, < d0) violating scenes and minimum.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any

OPTIMIZED = Path(str(resources.files("zenswarm.optimize").joinpath("optimized.toml")))
"""The optimized parameter file shipped in the package (`--params optimized`)."""


def evaluate(params_arg: str, which: str, workers: int) -> dict[str, Any]:
    """The result document of `zenswarm evaluate` (see `run`); raises ParamsError/ScenarioError."""
    from zenswarm.optimize.objective import summarize
    from zenswarm.optimize.parallel import evaluate_blocks, evaluate_many, worker_pool
    from zenswarm.optimize.scenes import VALIDATION_SEED, VALIDATION_SIZE, Scene, validation_scenes
    from zenswarm.params import PAPER_METHOD, Params, load_params
    from zenswarm.scenario import packaged_scenario

    if params_arg == "optimized":
        params_arg = str(OPTIMIZED)
    overrides = None if params_arg == "published" else load_params(params_arg)
    # 'published' is the paper's method; a parameter file picks its own rule (the default is 'vo')
    published = Params().with_overrides(PAPER_METHOD, source="published")
    params = (
        published if overrides is None else Params().with_overrides(overrides.table, source=overrides.source)
    )
    doc: dict[str, Any] = {"params": params_arg, "sets": {}}
    with worker_pool(workers) as pool:
        if which in ("validation", "all"):
            scenes = validation_scenes()
            res = evaluate_many(params, scenes, pool, chunks=max(1, workers)).results
            doc["validation_seed"] = VALIDATION_SEED
            for kind, subset in (
                ("validation (all)", res),
                (f"validation single ({VALIDATION_SIZE[0]})", [r for r in res if r.kind == "single"]),
                (f"validation multi ({VALIDATION_SIZE[1]})", [r for r in res if r.kind == "multi"]),
            ):
                doc["sets"][kind] = {"summary": summarize(subset).to_json()}
            doc["scenes"] = [r.to_json() for r in res]
        if which in ("paper", "all"):
            paper = []
            for n in (1, 2, 3, 4):
                sc = packaged_scenario(f"paper-{n}", overrides)
                paper.append((sc.params, Scene("multi", n, 0, sc)))
            rows = evaluate_blocks(paper, pool, chunks=max(1, workers)).results
            for r in rows:
                doc["sets"][r.name] = {"summary": summarize([r]).to_json()}
            doc["sets"]["paper 1-4"] = {"summary": summarize(rows).to_json()}
    return doc


def table(doc: dict[str, Any]) -> str:
    """A plain-text table of the sets of `doc`."""
    head = (
        f"{'set':<28} {'scenes':>6} {'F eq23':>8} {'F·G':>8} {'J':>9} {'0-viol.':>8} {'viol.':>7} "
        f"{'min inter [m]':>13} {'A2 viol. scenes':>15} {'min intra≥20s [m]':>17}"
    )
    lines = [head, "-" * len(head)]
    for name, entry in doc["sets"].items():
        s = entry["summary"]
        share = 1.0 - s["violating_scenes"] / s["scenes"] if s["scenes"] else math.nan
        dmin = "-" if s["min_inter_m"] is None else f"{s['min_inter_m']:.2f}"
        umin = "-" if s.get("min_intra_m") is None else f"{s['min_intra_m']:.2f}"
        lines.append(
            f"{name:<28} {s['scenes']:>6} {s['F_paper_mean']:>8.4f} {s['F_mean']:>8.4f} {s['J']:>9.4f} "
            f"{share:>7.0%} {s['violations']:>7} {dmin:>13} "
            f"{s.get('intra_violating_scenes', 0):>15} {umin:>17}"
        )
    return "\n".join(lines)
