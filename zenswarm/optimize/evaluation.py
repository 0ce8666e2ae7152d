"""Evaluate parameter sets on the fixed validation set and/or the four paper scenarios.

Validation: 50 single-swarm (docs/spec/model.md §4.3) + 50 multi-swarm encounter scenes, seed 900000001,
which the optimizer never trains on. Paper: paper-1..4.toml, shipped in the package
(`zenswarm.scenario.packaged_scenario`). The result document gives per set the fitness F, the
objective J (F·G: F times the goal-progress factor, minus the safety terms; see
zenswarm.optimize.objective), the share of scenes without inter-swarm violations, the worst
inter-swarm distance, and the intra-swarm (A2: same swarm, t ≥ 20 s, < d0) violating scenes and minimum.

An optimisation's output folder holds two parameter sets (`results.RUN_PARAMS`): params.toml, the
CMA-ES mean, and best.toml, the best candidate flown; `evaluate_run` scores both beside the
published parameters, all stacked in one pass.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from zenswarm.params import ParamOverrides, Params

OPTIMIZED = Path(str(resources.files("zenswarm.optimize").joinpath("optimized.toml")))
"""The optimized parameter file shipped in the package (`--params optimized`)."""
PUBLISHED = "published"


def _resolve(params_arg: str) -> tuple[str, Params, ParamOverrides | None]:
    """(name, the parameters, the file's overrides or None for 'published'); raises ParamsError."""
    from zenswarm.params import PAPER_METHOD, Params, load_params

    if params_arg == "optimized":
        params_arg = str(OPTIMIZED)
    if params_arg == PUBLISHED:
        # 'published' is the paper's method; a parameter file picks its own rule (the default is 'vo')
        return params_arg, Params().with_overrides(PAPER_METHOD, source=PUBLISHED), None
    overrides = load_params(params_arg)
    return params_arg, Params().with_overrides(overrides.table, source=overrides.source), overrides


def evaluate_all(params_args: list[str], which: str, workers: int) -> list[dict[str, Any]]:
    """The result document of each of `params_args` ('published', 'optimized' or a file), evaluated
    together (one stacked pass over the scenes); raises ParamsError/ScenarioError."""
    from zenswarm.optimize.objective import summarize
    from zenswarm.optimize.parallel import evaluate_blocks, evaluate_grid, worker_pool
    from zenswarm.optimize.scenes import VALIDATION_SEED, Scene, validation_scenes
    from zenswarm.scenario import packaged_scenario

    sets = [_resolve(a) for a in params_args]
    docs: list[dict[str, Any]] = [{"params": name, "sets": {}} for name, _, _ in sets]
    with worker_pool(workers) as pool:
        if which in ("validation", "all"):
            scenes = validation_scenes()
            per_set, _, _ = evaluate_grid([p for _, p, _ in sets], scenes, pool, max(1, workers))
            for doc, res in zip(docs, per_set, strict=True):
                doc["validation_seed"] = VALIDATION_SEED
                single = [r for r in res if r.kind == "single"]
                multi = [r for r in res if r.kind == "multi"]
                for kind, subset in (
                    ("validation (all)", res),
                    (f"validation single ({len(single)})", single),
                    (f"validation multi ({len(multi)})", multi),
                ):
                    doc["sets"][kind] = {"summary": summarize(subset).to_json()}
                doc["scenes"] = [r.to_json() for r in res]
        if which in ("paper", "all"):
            paper = []
            for _, _, overrides in sets:
                for n in (1, 2, 3, 4):
                    sc = packaged_scenario(f"paper-{n}", overrides)
                    paper.append((sc.params, Scene("multi", n, 0, sc)))
            rows = evaluate_blocks(paper, pool, chunks=max(1, workers)).results
            for i, doc in enumerate(docs):
                mine = rows[4 * i : 4 * i + 4]
                for r in mine:
                    doc["sets"][r.name] = {"summary": summarize([r]).to_json()}
                doc["sets"]["paper 1-4"] = {"summary": summarize(mine).to_json()}
    return docs


def evaluate(params_arg: str, which: str, workers: int) -> dict[str, Any]:
    """The result document of `zenswarm evaluate --params FILE` (see `evaluate_all`)."""
    return evaluate_all([params_arg], which, workers)[0]


def run_files(folder: Path) -> dict[str, tuple[Path, str]]:
    """The parameter files of an optimisation's output folder by summary.json key: (path, label);
    raises ParamsError when one is missing."""
    from zenswarm.optimize.results import RUN_PARAMS
    from zenswarm.params import ParamsError

    files = {key: (folder / name, label) for key, (name, label) in RUN_PARAMS.items()}
    missing = [str(path) for path, _ in files.values() if not path.is_file()]
    if missing:
        raise ParamsError(f"{folder}: not an optimize output folder (no {', '.join(missing)})")
    return files


def evaluate_run(folder: Path, which: str, workers: int) -> dict[str, Any]:
    """`zenswarm evaluate --params DIR`: the published parameters, the CMA-ES mean (params.toml) and
    the best candidate (best.toml) of the optimisation in `folder`, each a result document (with its
    `label`) under `parameters`, keyed 'published' and as in summary.json ('mean', 'best_candidate')."""
    files = run_files(folder)
    labelled = {PUBLISHED: (PUBLISHED, PUBLISHED)} | {k: (str(p), label) for k, (p, label) in files.items()}
    docs = evaluate_all([arg for arg, _ in labelled.values()], which, workers)
    out: dict[str, Any] = {"params": str(folder), "parameters": {}}
    for (key, (_, label)), doc in zip(labelled.items(), docs, strict=True):
        out["parameters"][key] = {"label": label, **doc}
        if "validation_seed" in doc:
            out["validation_seed"] = doc["validation_seed"]
    return out


TABLE_HEAD = (
    f"{'scenes':>6} {'F eq23':>8} {'F·G':>8} {'J':>9} {'0-viol.':>8} {'viol.':>7} "
    f"{'min inter [m]':>13} {'A2 viol. scenes':>15} {'min intra≥20s [m]':>17}"
)


def _cells(s: dict[str, Any]) -> str:
    share = 1.0 - s["violating_scenes"] / s["scenes"] if s["scenes"] else math.nan
    dmin = "-" if s["min_inter_m"] is None else f"{s['min_inter_m']:.2f}"
    umin = "-" if s.get("min_intra_m") is None else f"{s['min_intra_m']:.2f}"
    return (
        f"{s['scenes']:>6} {s['F_paper_mean']:>8.4f} {s['F_mean']:>8.4f} {s['J']:>9.4f} "
        f"{share:>7.0%} {s['violations']:>7} {dmin:>13} "
        f"{s.get('intra_violating_scenes', 0):>15} {umin:>17}"
    )


def table(doc: dict[str, Any]) -> str:
    """A plain-text table of the sets of `doc`."""
    head = f"{'set':<28} {TABLE_HEAD}"
    lines = [head, "-" * len(head)]
    lines += [f"{name:<28} {_cells(entry['summary'])}" for name, entry in doc["sets"].items()]
    return "\n".join(lines)


def run_table(doc: dict[str, Any]) -> str:
    """A plain-text table of `evaluate_run`'s document: per set, one row per parameter set."""
    entries = list(doc["parameters"].values())
    head = f"{'set':<28} {'parameters':<28} {TABLE_HEAD}"
    lines = [head, "-" * len(head)]
    for name in entries[0]["sets"]:
        for i, entry in enumerate(entries):
            lines.append(
                f"{name if i == 0 else '':<28} {entry['label']:<28} {_cells(entry['sets'][name]['summary'])}"
            )
    return "\n".join(lines)
