"""Whole commands as a user waits on them: wall time and CPU time of `zenswarm ...` in fresh processes.

Usage: ``nice -n 10 python -m benchmarks.commands [--reps 5] [--battery 20] [--cmaes] [--out FILE]``

Parts (each a subprocess of the installed `zenswarm` entry point, output folders in a temp dir):

* `simulate --no-plots scenarios/paper-4.toml`: the first invocation ("cold": bytecode and numba
  caches as found on disk, the OS file cache as left by whatever ran before) and the median of the
  next `--reps` ("warm"); once on the default path and once with `ZENSWARM_ENGINE=compiled` (numba's
  start-up paid, the machine code loaded from its on-disk cache).
* `zenswarm --help`.
* `battery-run` of the `zenswarm battery --count N --seed 0` scenes (`--battery N`, 0 skips it).
* with `--cmaes`: `zenswarm optimize` on the docs/spec/model.md §4.3 set-up (weights, λ = 8, 5
  single-swarm scenes, seed 1), `--generations` generations (default 100), early stopping off.

CPU time is the children's user + system time (`resource.RUSAGE_CHILDREN`); on this shared machine
it is the fairer figure when the load average is above the core count. The load average is recorded
beside every figure. Prints a table and writes JSON (default benchmarks/results/commands.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PAPER_4 = ROOT / "scenarios" / "paper-4.toml"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "commands.json"
ZENSWARM = [sys.executable, "-m", "zenswarm.cli"]
TARGETS = {"simulate_paper4_warm_s": 0.5, "battery_run_250_s": 60.0, "cmaes_100_generations_s": 15.0}


def timed(args: list[str], env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run `zenswarm args` once; wall and CPU seconds and the load average before."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    proc = subprocess.run(
        [*ZENSWARM, *args],
        cwd=ROOT,
        env={**os.environ, **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - w0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode not in (0, 1):  # battery-run exits 1 when a scene crashed
        raise RuntimeError(f"zenswarm {' '.join(args)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load_before": load}


def repeated(label: str, make_args: Any, reps: int, env: dict[str, str] | None = None) -> dict[str, Any]:
    """The first run (cold) and the median of `reps` more (warm) of `make_args(i)`."""
    runs = [timed(make_args(i), env) for i in range(reps + 1)]
    warm = runs[1:]
    out = {
        "command": label,
        "env": env or {},
        "cold": runs[0],
        "warm_wall_s_median": statistics.median(r["wall_s"] for r in warm),
        "warm_wall_s_min": min(r["wall_s"] for r in warm),
        "warm_cpu_s_median": statistics.median(r["cpu_s"] for r in warm),
        "load_median": statistics.median(r["load_before"] for r in runs),
        "reps": reps,
    }
    _print(
        label,
        out["cold"]["wall_s"],
        out["cold"]["cpu_s"],
        out["warm_wall_s_median"],
        out["warm_cpu_s_median"],
        out["load_median"],
    )
    return out


def _print(
    label: str, cold_w: float, cold_c: float, warm_w: float | None, warm_c: float | None, load: float
) -> None:
    warm = (
        f"{warm_w:8.2f} {warm_c:8.2f}" if warm_w is not None and warm_c is not None else f"{'-':>8} {'-':>8}"
    )
    print(f"{label:<52} {cold_w:8.2f} {cold_c:8.2f} {warm} {load:6.1f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.commands", description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=5, help="warm repetitions of the short commands (default 5)")
    ap.add_argument("--battery", type=int, default=20, metavar="N", help="battery-run of N scenes (0: skip)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="battery-run/optimize workers")
    ap.add_argument("--cmaes", action="store_true", help="also the §4.3 CMA-ES run")
    ap.add_argument("--generations", type=int, default=100, help="CMA-ES generations (default 100)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON output (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    tmp = Path(tempfile.mkdtemp(prefix="zenswarm-commands-"))
    results: dict[str, Any] = {}
    print(f"{'command':<52} {'cold s':>8} {'cold cpu':>8} {'warm s':>8} {'warm cpu':>8} {'load':>6}")
    try:

        def sim(i: int, tag: str = "default") -> list[str]:
            return ["simulate", "--no-plots", str(PAPER_4), "--out", str(tmp / f"sim-{tag}-{i}")]

        results["simulate_paper4"] = repeated("simulate --no-plots paper-4", sim, args.reps)
        results["simulate_paper4_compiled"] = repeated(
            "simulate --no-plots paper-4 (ZENSWARM_ENGINE=compiled)",
            lambda i: sim(i, "compiled"),
            args.reps,
            {"ZENSWARM_ENGINE": "compiled"},
        )
        results["help"] = repeated("zenswarm --help", lambda _i: ["--help"], args.reps)
        if args.battery > 0:
            scenes = tmp / "battery"
            subprocess.run(
                [*ZENSWARM, "battery", "--count", str(args.battery), "--seed", "0", "--out", str(scenes)],
                cwd=ROOT,
                check=True,
                stdout=subprocess.DEVNULL,
            )
            run = timed(
                ["battery-run", str(scenes), "--workers", str(args.workers), "--json", str(tmp / "b.json")]
            )
            run.update(scenes=args.battery, workers=args.workers, s_per_scene=run["wall_s"] / args.battery)
            results["battery_run"] = run
            _print(
                f"battery-run {args.battery} scenes, {args.workers} workers",
                run["wall_s"],
                run["cpu_s"],
                None,
                None,
                run["load_before"],
            )
        if args.cmaes:
            opt = [
                "optimize",
                "--optimize", "weights",
                "--popsize", "8",
                "--scenes", "5",
                "--mix", "single",
                "--generations", str(args.generations),
                "--patience", "0",
                "--seed", "1",
                "--workers", str(args.workers),
                "--no-progress",
                "--out", str(tmp / "opt"),
            ]  # fmt: skip
            run = timed(opt)
            run.update(generations=args.generations, workers=args.workers)
            results["cmaes"] = run
            _print(
                f"optimize §4.3, {args.generations} generations",
                run["wall_s"],
                run["cpu_s"],
                None,
                None,
                run["load_before"],
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load_after = os.getloadavg()
    print(
        f"load average before {load_before[0]:.1f}, after {load_after[0]:.1f} "
        f"({os.cpu_count()} cores; shared machine)"
    )
    doc = {
        "benchmark": "benchmarks.commands",
        "started": started,
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "loadavg_before": load_before,
            "loadavg_after": load_after,
        },
        "targets": TARGETS,
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
