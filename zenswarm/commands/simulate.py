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
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="output folder, refused if it holds an earlier run (default: runs/<scenario>, "
        "or runs/<scenario>-N if that holds one)",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the figures (no matplotlib import)")
    from zenswarm.commands.common import add_force_argument

    add_force_argument(parser)


def run(args: argparse.Namespace) -> int:
    from zenswarm.bounds import MAX_DISTANCE
    from zenswarm.commands.common import (
        bad_input,
        claim_out,
        comm_summary,
        load_run_or_report,
        number_problem,
        run_info,
        scenario_manifest,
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
    out = claim_out(args.out, Path("runs") / scenario.name, force=args.force)
    if out is None:
        return 2
    manifest = scenario_manifest(args, out, scenario, runtime="engine", jitter_m=args.jitter)

    from zenswarm.analysis.outputs import summary_line, write_outputs
    from zenswarm.engine import simulate
    from zenswarm.progress import Progress

    n = len(scenario.uavs)
    print(
        f"simulate {scenario.name}: {n} UAVs, seed {seed}, jitter ±{args.jitter} m; {comm_summary(scenario)}",
        flush=True,
    )
    total = scenario.params.max_steps
    with Progress(total, label="simulate", unit="steps") as bar:
        trajectory = simulate(scenario, neighbours=args.neighbours, on_step=lambda k, _n: bar.update(1))
        bar.finish()  # (every swarm may have arrived before t_max)
        bar.phase("writing outputs")
        metrics = write_outputs(trajectory, out, plots=not args.no_plots, run_info=run_info(scenario))
    manifest.finish("ok", steps=int(metrics["steps"]))
    print(summary_line(metrics))
    print(f"wrote {out}/")
    return 0
