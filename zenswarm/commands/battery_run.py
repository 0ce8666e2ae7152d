"""Run every scenario of a battery folder in parallel and print a table and the pass rate.

The scenes fly as stacked fleets of the batched engine (`optimize.batch.run_blocks`, bit-equal to
`zenswarm simulate` of each), a few tasks per worker of a spawn-context process pool (`stack_tasks`).

A scene passes when its minimum inter-swarm distance is at least the safe distance d0 and every
swarm arrives before `t_max` (numbers: `zenswarm.analysis.battery_run`). Exit 0 when the battery
ran (whatever the pass rate), 1 if a scene crashed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from zenswarm.params import ParamOverrides
    from zenswarm.scenario import Scenario

Row = dict[str, Any]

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

    from zenswarm.analysis.battery_run import format_summary, format_table, summarise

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

        rows = run_stacked(paths, scenarios, overrides, args.workers, on_done=done)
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


STACK_SAMPLES = 1_000_000
"""Cap on one stacked task, UAVs × samples (its trajectory arrays: 48 B per UAV-sample)."""


def stack_tasks(scenarios: list[Scenario], workers: int, cap: int = STACK_SAMPLES) -> list[list[int]]:
    """Scene indices cut into stacked tasks, largest first: stackable scenes (`batch.stack_key`)
    together, sorted by run length, in a multiple of `workers` parts of about equal work (UAV-samples),
    each at most `cap` unless one scene is larger."""
    from zenswarm.analysis.battery_run import samples
    from zenswarm.optimize.batch import stack_key

    sizes = [samples(sc) for sc in scenarios]
    total = sum(sizes)
    workers = max(workers, 1)
    parts = workers * max(1, -(-total // (workers * cap)))
    target = total / parts if total else 1.0
    groups: dict[Any, list[int]] = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(stack_key(sc, sc.params), []).append(i)
    tasks: list[list[int]] = []
    for members in groups.values():
        members.sort(key=lambda i: scenarios[i].params.max_steps)
        task: list[int] = []
        work = 0
        for i in members:
            if task and work + sizes[i] / 2 > target:
                tasks.append(task)
                task, work = [], 0
            task.append(i)
            work += sizes[i]
        if task:
            tasks.append(task)
    tasks.sort(key=lambda t: -sum(sizes[i] for i in t))
    return tasks


def evaluate_stack(paths: list[str], overrides: ParamOverrides | None) -> list[Row]:
    """Fly the scenes of `paths` as stacked fleets (`optimize.batch.run_blocks`, bit-equal to
    `simulate` of each) and return their table rows (without `scene`); a row's `wall_s` is its share
    of the stack's wall time by UAV-samples."""
    import dataclasses

    import numpy as np

    from zenswarm.analysis.battery_run import samples, scene_row
    from zenswarm.optimize.batch import run_blocks
    from zenswarm.scenario import load_scenario

    started = time.monotonic()
    scenarios = [load_scenario(p, overrides) for p in paths]
    trajs = run_blocks([(sc, sc.params) for sc in scenarios])
    # a stacked run's arrays are strided views of the stack's: the metrics read contiguous ones faster
    trajs = [
        dataclasses.replace(
            tr, position=np.ascontiguousarray(tr.position), velocity=np.ascontiguousarray(tr.velocity)
        )
        for tr in trajs
    ]
    wall = time.monotonic() - started
    total = sum(samples(sc) for sc in scenarios)
    return [scene_row(sc, tr, wall * samples(sc) / total) for sc, tr in zip(scenarios, trajs, strict=True)]


def run_stacked(
    paths: list[Path],
    scenarios: list[Scenario],
    overrides: ParamOverrides | None,
    workers: int,
    on_done: Callable[[Row], None] | None = None,
) -> list[Row]:
    """The rows of `paths` (their `scenarios`) flown as stacked tasks (`stack_tasks`, `evaluate_stack`)
    in a spawn-context process pool (in this process when one task); rows in the order of `paths`.
    A scene of a stack that raised gets `error` set and `passed = False`."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed

    tasks = stack_tasks(scenarios, workers)
    rows: dict[int, Row] = {}

    def finish(task: list[int], result: list[Row] | BaseException) -> None:
        for n, i in enumerate(task):
            stem = paths[i].stem
            if isinstance(result, BaseException):
                row = {"scene": stem, "error": f"{type(result).__name__}: {result}", "passed": False}
            else:
                row = {"scene": stem, **result[n]}
            rows[i] = row
            if on_done is not None:
                on_done(row)

    jobs = [[str(paths[i]) for i in t] for t in tasks]
    if workers <= 1 or len(tasks) <= 1:
        for task, job in zip(tasks, jobs, strict=True):
            try:
                result: list[Row] | BaseException = evaluate_stack(job, overrides)
            except Exception as exc:  # noqa: BLE001 - report the scenes of one crashed stack and go on
                result = exc
            finish(task, result)
        return [rows[i] for i in range(len(paths))]
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
        futures = {
            pool.submit(evaluate_stack, job, overrides): task for task, job in zip(tasks, jobs, strict=True)
        }
        for fut in as_completed(futures):
            try:
                result = fut.result()
            except Exception as exc:  # noqa: BLE001 - report the scenes of one crashed stack and go on
                result = exc
            finish(futures[fut], result)
    return [rows[i] for i in range(len(paths))]
