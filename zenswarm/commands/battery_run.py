"""Run every scenario of a battery folder in parallel and print a table and the pass rate.

A scene passes when its minimum inter-swarm distance is at least the safe distance d0 and every
swarm arrives before `t_max` (numbers: `zenswarm.analysis.battery_run`). Exit 0 when the battery
ran (whatever the pass rate), 1 if a scene crashed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "run a battery folder of scenarios in parallel; print a table and the pass rate"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dir", type=Path, metavar="DIR", help="folder of scenario TOML files (zenswarm battery)"
    )
    parser.add_argument("--workers", type=int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument(
        "--params", type=Path, metavar="P", help="TOML file of docs/spec/model.md §7 parameter overrides"
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the per-scene results as JSON")
    parser.add_argument(
        "--figure",
        type=Path,
        metavar="FILE",
        help="also draw the min inter- and intra-swarm distance of every scene (.png, .pdf or .svg)",
    )


def run(args: argparse.Namespace) -> int:
    from zenswarm.params import ParamsError, load_params
    from zenswarm.scenario import ScenarioError, load_scenario

    if args.workers < 1:
        print(f"zenswarm: error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.figure is not None and args.figure.suffix not in (".png", ".pdf", ".svg"):
        print(
            f"zenswarm: error: --figure {args.figure}: the name must end in .png, .pdf or .svg",
            file=sys.stderr,
        )
        return 2
    if not args.dir.is_dir():
        print(f"zenswarm: error: {args.dir}: not a folder", file=sys.stderr)
        return 2
    paths = sorted(args.dir.glob("*.toml"))
    if not paths:
        print(f"zenswarm: error: {args.dir}: no *.toml scenario files", file=sys.stderr)
        return 2
    try:
        overrides = load_params(args.params) if args.params is not None else None
        scenarios = [load_scenario(p, overrides) for p in paths]  # validate all before running
        d0_values = {sc.params.d0 for sc in scenarios}
    except (ScenarioError, ParamsError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2

    from tqdm import tqdm

    from zenswarm.analysis.battery_run import Row, format_summary, format_table, run_battery, summarise

    print(f"battery-run {args.dir}: {len(paths)} scenes, {args.workers} workers", flush=True)
    log_lines = not sys.stderr.isatty()  # no progress bar in a log file: one line per finished scene
    with tqdm(total=len(paths), unit="scene", disable=None, leave=False, file=sys.stderr) as bar:
        finished = [0]  # a disabled tqdm does not count, so count here

        def done(row: Row) -> None:
            bar.update(1)
            finished[0] += 1
            if log_lines:
                d = row.get("min_inter_swarm_distance_m")
                status = "ERROR" if "error" in row else "pass" if row["passed"] else "FAIL"
                print(
                    f"[{finished[0]}/{len(paths)}] {row['scene']}: {d} m, {status}",
                    file=sys.stderr,
                    flush=True,
                )

        rows = run_battery(paths, overrides, args.workers, on_done=done, scenarios=scenarios)
    summary = summarise(rows)
    d0 = next(iter(d0_values)) if len(d0_values) == 1 else None
    print(format_table(rows))
    print()
    print(format_summary(summary, d0))
    if args.json is not None:
        doc: Row = {"dir": str(args.dir), "params": str(args.params) if args.params else None}
        doc.update(summary=summary, scenes=rows)
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        except OSError as exc:
            print(f"zenswarm: error: cannot write {args.json}: {exc.strerror}", file=sys.stderr)
            return 2
        print(f"wrote {args.json}")
    if args.figure is not None:
        from zenswarm.analysis.plots import close, figure_bytes, plot_battery
        from zenswarm.files import atomic_write

        fig = plot_battery(rows, args.dir.name)
        try:
            args.figure.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(args.figure, figure_bytes(fig, args.figure.suffix[1:]))
        except OSError as exc:
            print(f"zenswarm: error: cannot write {args.figure}: {exc.strerror}", file=sys.stderr)
            return 2
        finally:
            close(fig)
        print(f"wrote {args.figure}")
    return 1 if summary["errors"] else 0
