"""Fly a scenario with the in-process engine and write metrics.json, trajectory.npz and the figures."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "run a scenario in-process (vectorised engine)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file (see scenarios/)")
    add_run_arguments(parser)
    parser.add_argument(
        "--neighbours",
        choices=["auto", "dense", "kdtree"],
        default="auto",
        help="candidate-pair search (results are identical; default: auto)",
    )
    parser.add_argument(
        "--jitter",
        type=float,
        default=0.0,
        metavar="M",
        help="jitter initial positions uniformly by ±M m per axis (robustness runs, seeded by --seed)",
    )
    from zenswarm.commands.common import add_comm_arguments

    add_comm_arguments(parser)  # its --seed also seeds --jitter


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments shared by `simulate` and `launch`."""
    parser.add_argument("--params", type=Path, metavar="P", help="TOML file of parameter overrides (§7 keys)")
    parser.add_argument("--out", type=Path, metavar="DIR", help="output folder (default: runs/<scenario>)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures (no matplotlib import)")


def run(args: argparse.Namespace) -> int:
    from zenswarm.bounds import MAX_DISTANCE
    from zenswarm.commands.common import (
        bad_input,
        comm_summary,
        load_run_or_report,
        number_problem,
        prepare_out,
        run_info,
    )

    scenario = load_run_or_report(args)
    if scenario is None:
        return 2
    problem = number_problem("--jitter", args.jitter, 0.0, MAX_DISTANCE)
    if problem is not None:
        return bad_input(problem)
    seed = scenario.seed
    if args.jitter > 0:
        scenario = scenario.jittered(args.jitter, 0 if seed is None else seed)
    out = args.out or Path("runs") / scenario.name
    if not prepare_out(out):
        return 2

    from tqdm import tqdm

    from zenswarm.analysis.outputs import summary_line, write_outputs
    from zenswarm.engine import simulate

    n = len(scenario.uavs)
    print(
        f"simulate {scenario.name}: {n} UAVs, seed {seed}, jitter ±{args.jitter} m; {comm_summary(scenario)}",
        flush=True,
    )
    total = scenario.params.max_steps
    with tqdm(total=total, unit="step", disable=None, leave=False) as bar:
        trajectory = simulate(scenario, neighbours=args.neighbours, on_step=lambda k, _n: bar.update(1))
    metrics = write_outputs(trajectory, out, plots=not args.no_plots, run_info=run_info(scenario))
    print(summary_line(metrics))
    print(f"wrote {out}/")
    return 0
