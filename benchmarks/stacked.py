"""Stacked simulation throughput: battery-sized scenes flown as stacked fleets over every core.

    python -m benchmarks.stacked [--count 40] [--workers 2] [--rules paper vo] [--numpy] [--out FILE]

The scenes are `zenswarm battery --count N --seed 0` encounters (2-4 swarms, ≈ 20-30 UAVs each).
Per rule they are split into one stack per worker (`commands.battery_run.stack_tasks` with no
size cap) and flown by `optimize.batch.run_blocks` in a spawn pool whose workers have flown a
warm-up stack first (numba loaded, its cache read), so start-up is not timed. agent-steps = Σ over
runs of UAVs flying × steps. Reported: agent-steps per wall second (the pool from submit to the
last result) and per worker CPU second (the simulation alone), beside the load average.
`--numpy` also flies the NumPy path (`ZENSWARM_ENGINE=numpy`, a per-step `decide` from Python).

Prints the figures and writes benchmarks/results/stacked.json. Not a timed test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results" / "stacked.json"


def _fly(paths: list[str], rule: str) -> tuple[int, float]:
    """Fly `paths` with `rule` as one stacked fleet: (agent-steps, CPU seconds)."""
    from zenswarm.optimize.batch import BatchStats, run_blocks
    from zenswarm.params import ParamOverrides
    from zenswarm.scenario import load_scenario

    scenarios = [load_scenario(p, ParamOverrides({"avoidance": rule}, rule)) for p in paths]
    stats = BatchStats()
    c0 = time.process_time()
    run_blocks([(sc, sc.params) for sc in scenarios], stats)
    return stats.agent_steps, time.process_time() - c0


def _init(engine: str) -> None:
    os.environ["ZENSWARM_ENGINE"] = engine


def _warm(path: str, rule: str) -> None:
    """Fly one scene, then hold the worker a while so that every worker gets a warm-up."""
    _fly([path], rule)
    time.sleep(1.0)


def measure(paths: list[Path], rule: str, workers: int, engine: str) -> dict[str, Any]:
    from zenswarm.commands.battery_run import stack_tasks
    from zenswarm.params import ParamOverrides
    from zenswarm.scenario import load_scenario

    scenarios = [load_scenario(p, ParamOverrides({"avoidance": rule}, rule)) for p in paths]
    tasks = stack_tasks(scenarios, workers, cap=1 << 62)
    jobs = [[str(paths[i]) for i in t] for t in tasks]
    ctx = get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init, initargs=(engine,)) as pool:
        list(pool.map(_warm, [str(paths[0])] * workers, [rule] * workers))  # imports, numba
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        outs = list(pool.map(_fly, jobs, [rule] * len(jobs)))
        wall = time.perf_counter() - t0
    steps = sum(s for s, _ in outs)
    cpu = sum(c for _, c in outs)
    return {
        "rule": rule,
        "engine": engine,
        "scenes": len(paths),
        "uavs": sum(len(sc.uavs) for sc in scenarios),
        "stacks": len(jobs),
        "agent_steps": steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "agent_steps_per_wall_s": steps / wall,
        "agent_steps_per_cpu_s": steps / cpu,
        "load_before": load0,
        "load_after": os.getloadavg()[0],
    }


def main(argv: list[str] | None = None) -> int:
    from zenswarm.battery import generate_battery, write_battery

    ap = argparse.ArgumentParser(prog="python -m benchmarks.stacked", description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=40, help="battery scenes (default 40)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rules", nargs="+", default=["paper", "vo"], choices=["paper", "vo"])
    ap.add_argument("--numpy", action="store_true", help="also the NumPy path")
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="zenswarm-stacked-") as tmp:
        paths = write_battery(generate_battery(a.count, 0), Path(tmp))
        print(f"{'rule':<6} {'engine':<9} {'UAVs':>5} {'M agent-steps':>13} {'wall s':>7} {'cpu s':>7} "
              f"{'M/s wall':>9} {'M/cpu s':>8} {'load':>5}")  # fmt: skip
        for rule in a.rules:
            for engine in ("compiled", "numpy") if a.numpy else ("compiled",):
                r = measure(paths, rule, a.workers, engine)
                rows.append(r)
                print(
                    f"{rule:<6} {engine:<9} {r['uavs']:>5} {r['agent_steps'] / 1e6:>13.2f} "
                    f"{r['wall_s']:>7.2f} {r['cpu_s']:>7.2f} {r['agent_steps_per_wall_s'] / 1e6:>9.2f} "
                    f"{r['agent_steps_per_cpu_s'] / 1e6:>8.2f} {r['load_before']:>5.1f}",
                    flush=True,
                )
    doc = {"host": platform.node(), "cpus": os.cpu_count(), "workers": a.workers, "results": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
