"""Evaluate a parameter set, or an optimisation's two, on the fixed validation set and/or the four
paper scenarios.

Prints, per set, fitness F, the objective J, the share of scenes without inter-swarm violations,
the worst inter-swarm distance and the intra-swarm violations (see `zenswarm.optimize.evaluation`).
`--params DIR` (an optimize output folder) prints three rows per set: the published parameters, the
CMA-ES mean (DIR/params.toml) and the best candidate flown (DIR/best.toml).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

HELP = "fitness and inter-swarm safety of a parameter set (validation set, paper scenarios)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--params",
        default="published",
        metavar="P",
        help="TOML of §7 overrides, an optimize output folder (its params.toml and best.toml, beside "
        "the published parameters), 'published' (default) or 'optimized' (zenswarm/optimize/optimized.toml)",
    )
    parser.add_argument("--scenes", choices=["validation", "paper", "all"], default="all")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="W")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the results as JSON")


def run(args: argparse.Namespace) -> int:
    from zenswarm.commands.common import bad_input
    from zenswarm.optimize.evaluation import evaluate, evaluate_run, run_table, table
    from zenswarm.params import ParamsError
    from zenswarm.scenario import ScenarioError

    if args.workers < 1:
        return bad_input(f"--workers must be >= 1, got {args.workers}")
    folder = Path(args.params)
    try:
        if folder.is_dir():
            doc = evaluate_run(folder, args.scenes, args.workers)
        else:
            doc = evaluate(args.params, args.scenes, args.workers)
    except (ParamsError, ScenarioError) as exc:
        return bad_input(str(exc))
    print(f"evaluate --params {args.params} (validation seed {doc.get('validation_seed', '-')})")
    if "parameters" in doc:
        for entry in doc["parameters"].values():
            print(f"  {entry['label']:<28} {entry['params']}")
        print(run_table(doc))
    else:
        print(table(doc))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0
