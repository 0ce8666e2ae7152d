"""Fly a grid of runs: scenario files and generated batteries × seeds × parameter values.

Writes DIR/sweep.json (the resolved plan), DIR/results.csv (one row per run, appended as runs
finish: scenario, seed, the grid values and every scalar of metrics.json) and the figures
(by-<key>.png per swept key, a heat map over two keys). A rerun into the same DIR flies only the
runs that results.csv lacks; each invocation writes DIR/manifest.json. The sweep file format:
`zenswarm.sweep.plan`; an example: scenarios/sweeps/example.toml. Exit 0 when every run flew, 1 if
some failed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

HELP = "fly a grid over scenarios, batteries, seeds and parameters; results.csv (resumable) and figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", type=Path, metavar="SWEEP.toml", help="sweep file (see scenarios/sweeps/)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (resumable)")
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="worker processes of the engine runtime (default: every core)",
    )
    parser.add_argument(
        "--heatmap", metavar="KEY1,KEY2", help="grid keys of the heat map (default: the first two swept keys)"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the figures (no matplotlib import)")
    parser.add_argument("--dry-run", action="store_true", help="write sweep.json and print the plan only")


def run(args: argparse.Namespace) -> int:
    from zenswarm.commands.common import RunManifest, bad_input, prepare_out
    from zenswarm.sweep.execute import PLAN, RESULTS, execute, write_plan
    from zenswarm.sweep.plan import SweepError, format_value, load_sweep

    if args.workers < 1:
        return bad_input(f"--workers must be >= 1, got {args.workers}")
    try:
        plan = load_sweep(args.sweep)
    except SweepError as exc:
        return bad_input(str(exc))
    heatmap: tuple[str, str] | None = None
    if args.heatmap is not None:
        keys = [k.strip() for k in args.heatmap.split(",")]
        swept = [k for k, vs in plan.grid.items() if len(vs) >= 2]
        if len(keys) != 2 or keys[0] == keys[1] or not set(keys) <= set(swept):
            return bad_input(
                f"--heatmap wants two different swept grid keys (of {', '.join(swept)}), got {args.heatmap!r}"
            )
        heatmap = (keys[0], keys[1])
    f = plan.file
    runtime = (
        "engine" if f.runtime == "engine" else f"launch ({plan.mode}{f', rate {f.rate:g}' if f.rate else ''})"
    )
    workers = f", {args.workers} workers" if f.runtime == "engine" else ", one run after the other"
    print(
        f"sweep {args.sweep}: {len(plan.scenes)} scenes × {len(f.seeds)} seeds × {plan.points} grid points "
        f"({', '.join(f'{k}: {len(v)}' for k, v in plan.grid.items())}) = {len(plan.runs)} runs, "
        f"{runtime}{workers}",
        flush=True,
    )
    if args.dry_run:
        try:
            write_plan(plan, args.out)
        except OSError as exc:
            return bad_input(f"cannot write {args.out / PLAN}: {exc.strerror}")
        print(f"wrote {args.out / PLAN}")
        return 0
    if not prepare_out(args.out):
        return 2
    manifest = RunManifest(
        args,
        args.out,
        parameters={"grid": {k: [format_value(v) for v in vs] for k, vs in plan.grid.items()}},
        seeds={"seeds": list(f.seeds)},
        inputs=[args.sweep],
        extra={"runs": len(plan.runs), "runtime": runtime, "workers": args.workers},
    )
    try:
        outcome, rows = execute(plan, args.out, workers=args.workers)
    except SweepError as exc:
        manifest.finish("refused")
        return bad_input(str(exc))
    except OSError as exc:
        manifest.finish("failed")
        return bad_input(f"cannot write {args.out}: {exc.strerror}")
    except BaseException:
        manifest.finish("interrupted")
        raise
    manifest.finish(
        "ok" if not outcome.failed else f"{outcome.failed} runs failed",
        flown=outcome.flown,
        skipped=outcome.skipped,
    )
    steps = outcome.stats.agent_steps
    speed = (
        f", {steps / outcome.wall_s / 1e6:.2f} M agent-steps/s"
        if outcome.flown and outcome.wall_s > 0
        else ""
    )
    print(
        f"flew {outcome.flown} runs in {outcome.wall_s:.1f} s ({steps:,} agent-steps{speed}); "
        f"{outcome.skipped} already there; {outcome.failed} failed"
    )
    print(_summary(rows))
    if not args.no_figures and rows:
        from zenswarm.sweep.figures import render

        for path in render(rows, plan.grid, args.out, heatmap):
            print(f"wrote {path}")
    print(f"wrote {args.out / RESULTS} ({len(rows)} of {len(plan.runs)} runs), {args.out / PLAN}")
    return 1 if outcome.failed else 0


def _summary(rows: list[dict[str, str]]) -> str:
    dists = [(float(r["min_inter_swarm_distance_m"]), r) for r in rows if r.get("min_inter_swarm_distance_m")]
    violating = sum(1 for r in rows if r.get("violations") not in (None, "", "0"))
    text = f"runs with inter-swarm violations: {violating}/{len(rows)}"
    if dists:
        d, worst = min(dists, key=lambda x: x[0])
        text += f"; worst min inter-swarm distance {d:.2f} m ({worst['scenario']}, seed {worst['seed']})"
    return text
