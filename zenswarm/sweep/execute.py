"""Running a sweep plan into a folder: results.csv appended as runs finish, resumable; sweep.json.

`DIR/results.csv`: one row per run, columns `scenario, source, scene_seed, seed, <grid keys…>,
runtime`, then every metric of metrics.json that is not a table (`zenswarm.analysis.metrics.
run_metrics`, the numbers `zenswarm simulate` writes; a pair such as `min_inter_swarm_pair` as
`uav1-uav4`), sorted by name. Floats are written as their shortest repr (they read back exactly);
None is empty. A row is written and flushed as soon as its run has finished, so an interrupted
sweep keeps every finished run; a torn last line (a crash mid-write) is dropped on the next start.
A rerun skips every run whose (scenario, seed, grid values) already has a row (`Run.key`).

`runtime = "engine"`: the pending runs are grouped by `batch.stack_key` (runs whose parameters
differ only in per-row gains, w1..w4, k, the rule's `row_gains`, and in t_max, and whose link
conditions are equal, share a group; their seeds may differ), and
each group, sorted by run length, is cut into tasks of equal work, a multiple of the worker count
of them and at most `MAX_TASK_SAMPLES` UAV-samples each (memory: the stack's trajectory arrays),
so a small sweep flies one large stack per worker (`make_tasks`). A task is one
stacked fleet (`batch.run_blocks`: bit-equal to `simulate` of each run) flown and scored in a worker
of a spawn-context process pool, largest tasks first.

`runtime = "launch"`: one `zenswarm launch` after the other (subprocess; `mode`, `rate`), each in
`DIR/launch/<run>/` with the scenario and `--params` files it flew, its log and its run folder.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, TextIO

import msgspec
import numpy as np

from zenswarm import progress
from zenswarm.optimize.batch import BatchStats, run_blocks, stack_key
from zenswarm.scenario import Scenario
from zenswarm.sweep.plan import Plan, Run, SweepError, format_value, run_key

RESULTS = "results.csv"
PLAN = "sweep.json"
LAUNCH_DIR = "launch"
PREFIX = ("scenario", "source", "scene_seed", "seed")
MAX_TASK_SAMPLES = 3_000_000
"""Cap on a task's stack, UAVs × samples (its position and velocity arrays: 48 B per UAV-sample)."""
LOG_EVERY_S = 10.0

Row = dict[str, str]


# --- results.csv -----------------------------------------------------------------------------------


def metric_cells(metrics: dict[str, Any]) -> Row:
    """The metrics that go into results.csv: every value that is not a table, as text."""
    out: Row = {}
    for name, value in metrics.items():
        if isinstance(value, dict):
            continue
        if isinstance(value, list):
            out[name] = "-".join(str(v) for v in value)
        else:
            out[name] = format_value(value)
    return out


class Results:
    """results.csv of one sweep folder: the rows already there, and appending (flushed per row)."""

    def __init__(self, path: Path, prefix: Sequence[str], runtime: str) -> None:
        self.path = path
        self.prefix = list(prefix)
        self.runtime = runtime
        self.columns: list[str] | None = None
        self.rows: dict[tuple[str, ...], Row] = {}
        self._fh: TextIO | None = None
        if path.exists():
            self._read()

    def _read(self) -> None:
        text = self.path.read_text(encoding="utf-8")
        if text and not text.endswith("\n"):  # torn last line: the run is flown again
            text = text[: text.rfind("\n") + 1]
            self.path.write_text(text, encoding="utf-8")
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None)
        if header is None:
            return
        if header[: len(self.prefix)] != self.prefix:
            raise SweepError(
                f"{self.path}: written by another sweep (columns {header[: len(self.prefix)]}, "
                f"this sweep's {self.prefix}); use another --out"
            )
        self.columns = header
        n_keys = len(self.prefix) - 1  # the runtime column follows the grid keys
        for cells in reader:
            if len(cells) != len(header):
                continue
            row = dict(zip(header, cells, strict=True))
            if row["runtime"] != self.runtime:
                raise SweepError(
                    f"{self.path}: holds runs of runtime {row['runtime']!r}, this sweep flies "
                    f"{self.runtime!r}; use another --out"
                )
            grid = [row[c] for c in self.prefix[len(PREFIX) : n_keys]]
            self.rows[run_key(row["scenario"], row["seed"], grid)] = row

    def append(self, run: Run, metrics: dict[str, Any]) -> Row:
        cells = metric_cells(metrics)
        row: Row = {
            "scenario": run.scene.name,
            "source": run.scene.source,
            "scene_seed": format_value(run.scene.scene_seed),
            "seed": str(run.seed),
            **{k: format_value(v) for k, v in run.values.items()},
            "runtime": self.runtime,
        }
        new = self.columns is None
        columns = self.columns = self.columns or [*self.prefix, *sorted(cells)]
        if self._fh is None:
            self._fh = self.path.open("a", encoding="utf-8", newline="")
            if new:
                csv.writer(self._fh, lineterminator="\n").writerow(columns)
        row.update({c: cells.get(c, "") for c in columns[len(self.prefix) :]})
        csv.writer(self._fh, lineterminator="\n").writerow([row[c] for c in columns])
        self._fh.flush()
        self.rows[run.key] = row
        return row

    def close(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None


# --- progress --------------------------------------------------------------------------------------


class Progress(progress.Progress):
    """The sweep's runs (`zenswarm.progress`): a tqdm bar on a terminal, else a line
    `sweep: 120/600 runs (20 %), 35 s` every 10 % or 10 s."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None, every_s: float = LOG_EVERY_S):
        super().__init__(total, label="sweep", unit="runs", done=done, stream=stream, every_s=every_s)


# --- the engine runtime ----------------------------------------------------------------------------


def samples(sc: Scenario) -> int:
    """A run's size for memory and balance: UAVs × recorded samples at most."""
    return len(sc.uavs) * (sc.params.max_steps + 1)


def make_tasks(runs: Sequence[Run], workers: int, max_samples: int = MAX_TASK_SAMPLES) -> list[list[Run]]:
    """Runs cut into stackable tasks (see the module docstring), largest first.

    The work (UAV-samples) is cut into a multiple of `workers` parts of at most `max_samples`: one
    stack per worker for a small sweep (the larger a stack, the faster per agent-step). Each group of
    stackable runs, sorted by run length, gets its share of parts as contiguous slices of equal work.
    """
    total = sum(samples(r.scenario) for r in runs)
    workers = max(workers, 1)
    target = total / (workers * max(1, math.ceil(total / (workers * max_samples)))) if total else 1.0
    groups: dict[Any, list[Run]] = {}
    for r in runs:
        groups.setdefault(_group_key(r), []).append(r)
    tasks: list[list[Run]] = []
    for members in groups.values():
        members = sorted(members, key=lambda r: r.scenario.params.max_steps)
        work = sum(samples(r.scenario) for r in members)
        parts = max(1, round(work / target))
        task: list[Run] = []
        made, done, uavs = 0, 0, 0
        for r in members:
            n, length = len(r.scenario.uavs), r.scenario.params.max_steps + 1
            part_end = work * (made + 1) / parts  # where the current part's share of the work ends
            if task and (done + samples(r.scenario) / 2 > part_end or (uavs + n) * length > max_samples):
                tasks.append(task)
                task, uavs, made = [], 0, made + 1
            task.append(r)
            uavs += n
            done += samples(r.scenario)
        if task:
            tasks.append(task)
    tasks.sort(key=lambda t: -sum(samples(r.scenario) for r in t))
    return tasks


def _group_key(run: Run) -> Any:
    """Runs with equal keys share a stack: the parameters' structure and the link conditions
    (`batch.stack_key`; each run keeps its own seed)."""
    return stack_key(run.scenario, run.scenario.params)


@dataclass(slots=True)
class TaskOutput:
    metrics: list[dict[str, Any]]
    stats: BatchStats = field(default_factory=BatchStats)
    """The simulation's work and time (`run_blocks`)."""
    cpu_s: float = 0.0
    """CPU time of the whole task in its worker: simulation and metrics [s]."""


def fly_task(scenarios: list[Scenario]) -> TaskOutput:
    """Fly scenarios (their params applied) as one stack and compute their metrics."""
    from zenswarm.analysis.metrics import run_metrics

    c_task = time.process_time()
    stats = BatchStats()
    trajectories = run_blocks([(sc, sc.params) for sc in scenarios], stats)
    out = []
    for tr in trajectories:
        # a stacked run's arrays are strided views of the stack's: the metrics read contiguous ones faster
        tr = dataclasses.replace(
            tr, position=np.ascontiguousarray(tr.position), velocity=np.ascontiguousarray(tr.velocity)
        )
        m = run_metrics(tr)
        out.append({k: v for k, v in m.items() if not isinstance(v, dict)})
    return TaskOutput(out, stats, time.process_time() - c_task)


def _fly(scenarios: list[Scenario]) -> TaskOutput:
    return fly_task(scenarios)


@dataclass(slots=True)
class Outcome:
    total: int
    skipped: int
    flown: int = 0
    failed: int = 0
    wall_s: float = 0.0
    stats: BatchStats = field(default_factory=BatchStats)
    cpu_s: float = 0.0
    """Worker CPU time, simulation and metrics [s] (engine runtime)."""
    errors: list[str] = field(default_factory=list)


def run_engine(
    tasks: list[list[Run]],
    workers: int,
    on_task: Callable[[list[Run], TaskOutput], None],
    on_error: Callable[[list[Run], BaseException], None],
) -> None:
    """Fly `tasks` in a spawn-context pool of `workers` (in this process when 1)."""
    jobs = [[r.scenario for r in t] for t in tasks]
    if workers <= 1 or len(tasks) <= 1:
        for task, job in zip(tasks, jobs, strict=True):
            try:
                out = _fly(job)
            except Exception as exc:  # noqa: BLE001 - report one failed task and go on
                on_error(task, exc)
            else:
                on_task(task, out)
        return
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=get_context("spawn")) as pool:
        pending: dict[Future[TaskOutput], list[Run]] = {}
        try:
            for task, job in zip(tasks, jobs, strict=True):
                pending[pool.submit(_fly, job)] = task
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    task = pending.pop(fut)
                    try:
                        out = fut.result()
                    except Exception as exc:  # noqa: BLE001 - report one failed task and go on
                        on_error(task, exc)
                    else:
                        on_task(task, out)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


# --- the launch runtime ----------------------------------------------------------------------------


def run_dir_name(run: Run) -> str:
    digest = hashlib.sha1("\x1f".join(run.key).encode()).hexdigest()[:8]
    return f"{run.scene.name}-seed{run.seed}-{digest}"


def launch_files(run: Run, folder: Path) -> tuple[Path, Path | None]:
    """Write the scenario (with the run's seed) and the `--params` file a launch of `run` flies."""
    folder.mkdir(parents=True, exist_ok=True)
    doc = msgspec.toml.decode(run.scene.toml)
    doc["seed"] = run.seed
    if run.comm:
        doc["comm"] = {**doc.get("comm", {}), **run.comm}
    scenario = folder / "scenario.toml"
    scenario.write_bytes(msgspec.toml.encode(doc))
    if not run.overrides:
        return scenario, None
    params = folder / "params.toml"
    params.write_bytes(msgspec.toml.encode(run.overrides))
    return scenario, params


def launch_run(run: Run, folder: Path, mode: str, rate: float | None) -> dict[str, Any]:
    """Fly `run` with `zenswarm launch` in `folder`; its metrics.json (raises RuntimeError on failure)."""
    scenario, params = launch_files(run, folder)
    out = folder / "run"
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scenario), "--out", str(out), "--force"]
    cmd += ["--no-plots", "--mode", mode]
    if params is not None:
        cmd += ["--params", str(params)]
    if rate is not None:
        cmd += ["--rate", repr(rate)]
    log = folder / "launch.log"
    with log.open("w", encoding="utf-8") as fh:
        code = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=False).returncode
    if code != 0:
        raise RuntimeError(f"zenswarm launch exited with {code} (log: {log})")
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return metrics


# --- a whole sweep ---------------------------------------------------------------------------------


def runtime_label(plan: Plan) -> str:
    return "engine" if plan.file.runtime == "engine" else f"launch-{plan.mode}"


def write_plan(plan: Plan, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{PLAN}.tmp"
    tmp.write_text(json.dumps(plan.describe(), indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out / PLAN)


def open_results(plan: Plan, out: Path) -> Results:
    return Results(out / RESULTS, [*PREFIX, *plan.keys, "runtime"], runtime_label(plan))


def execute(
    plan: Plan,
    out: Path,
    *,
    workers: int,
    stream: TextIO | None = None,
    log: Callable[[str], None] = print,
) -> tuple[Outcome, list[Row]]:
    """Fly the runs of `plan` that `out/results.csv` lacks; the outcome and the plan's rows."""
    write_plan(plan, out)
    results = open_results(plan, out)
    pending = [r for r in plan.runs if r.key not in results.rows]
    outcome = Outcome(total=len(plan.runs), skipped=len(plan.runs) - len(pending))
    if outcome.skipped:
        log(f"sweep: {outcome.skipped} of {outcome.total} runs already in {results.path}, skipped")
    t0 = time.monotonic()
    progress = Progress(len(plan.runs), outcome.skipped, stream)

    def failed(task: list[Run], exc: BaseException) -> None:
        outcome.failed += len(task)
        names = ", ".join(f"{r.scene.name} seed {r.seed}" for r in task[:3])
        more = f" and {len(task) - 3} more" if len(task) > 3 else ""
        message = f"sweep: {len(task)} runs failed ({names}{more}): {type(exc).__name__}: {exc}"
        outcome.errors.append(message)
        print(message, file=stream or sys.stderr)

    try:
        if plan.file.runtime == "engine":

            def finished(task: list[Run], output: TaskOutput) -> None:
                for r, m in zip(task, output.metrics, strict=True):
                    results.append(r, m)
                outcome.flown += len(task)
                outcome.stats.add(output.stats)
                outcome.cpu_s += output.cpu_s
                progress.update(len(task))

            tasks = make_tasks(pending, workers)
            run_engine(tasks, workers, finished, failed)
        else:
            for r in pending:
                t1 = time.monotonic()
                try:
                    m = launch_run(r, out / LAUNCH_DIR / run_dir_name(r), plan.mode, plan.file.rate)
                except (RuntimeError, OSError, ValueError) as exc:
                    failed([r], exc)
                    continue
                results.append(r, m)
                outcome.flown += 1
                steps = int(m.get("steps") or 0) * int(m.get("n_uavs") or 0)
                outcome.stats.add(BatchStats(0, steps, time.monotonic() - t1, 0, 0.0, 0))
                progress.update(1)
    finally:
        results.close()
        progress.close()
        outcome.wall_s = time.monotonic() - t0
    rows = [results.rows[r.key] for r in plan.runs if r.key in results.rows]
    return outcome, rows
