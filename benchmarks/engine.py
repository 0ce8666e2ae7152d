"""Engine throughput: agent-steps/s (N × steps/s) of the vectorised engine against a plain Python loop.

Usage: ``OPENBLAS_NUM_THREADS=1 python -m benchmarks.engine [--quick] [--out FILE]``

Both run the full model (flocking, CPA rule, constraints, arrival check) from the same state:
paper scenario 4 at t = 25 s for N = 9, and generated grid scenes (`benchmarks.scenes`) at t = 5 s
for larger N, where inter-swarm CPA threats are active. The engine uses its default neighbour
search (dense up to `DENSE_MAX_N`, KD-tree above); the loop visits all N−1 others per UAV. Each figure
is the median over repetitions of a fixed number of steps after warm-up; the machine is shared, so
the spread (min–max) and the load average are recorded as well. Also reported: the whole-run engine
time of paper scenario 4, the engine/loop agreement and the dense/KD-tree bit-equality.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy

from benchmarks.baseline_loop import LoopEngine
from benchmarks.scenes import grid_scene
from zenswarm.engine import DENSE_MAX_N, Engine, Neighbours, candidate_pairs, simulate
from zenswarm.params import PAPER_METHOD, Params
from zenswarm.scenario import Scenario, load_scenario

PAPER_RULE = Params().with_overrides(PAPER_METHOD, source="benchmark")
"""The baseline loop implements the paper's rule, so both sides fly it."""

ROOT = Path(__file__).resolve().parents[1]
PAPER_4 = ROOT / "scenarios" / "paper-4.toml"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "engine.json"

SIZES = (9, 30, 100, 300, 1000, 3000)
# steps timed per repetition, and repetitions: (engine steps, engine reps, loop steps, loop reps)
PLAN = {
    9: (300, 7, 30, 5),
    30: (200, 7, 10, 5),
    100: (100, 7, 2, 5),
    300: (50, 5, 1, 3),
    1000: (20, 5, 1, 3),
    3000: (10, 5, 1, 1),
}
QUICK_SIZES = (9, 30, 100, 300, 1000)
QUICK_PLAN = {n: (max(e // 2, 5), 3, ls, min(lr, 2)) for n, (e, _, ls, lr) in PLAN.items()}


def scene(n: int) -> tuple[Scenario, int]:
    """The scenario for size n and its number of warm-up steps."""
    if n == 9:
        return load_scenario(PAPER_4), 250
    return grid_scene(n, params=PAPER_RULE), 50


def warmed_engine(n: int, neighbours: Neighbours = "auto") -> Engine:
    sc, warm = scene(n)
    engine = Engine(sc, neighbours)
    for _ in range(warm):
        engine.step()
    return engine


def _time(run: Callable[[], None]) -> tuple[float, float]:
    """Wall and CPU time [s] of run()."""
    w0, c0 = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - w0, time.process_time() - c0


def _engine_steps(engine: Engine, steps: int) -> Callable[[], None]:
    def run() -> None:
        for _ in range(steps):
            engine.step()

    return run


def _loop_steps(loop: LoopEngine, steps: int) -> Callable[[], None]:
    def run() -> None:
        for _ in range(steps):
            loop.step()

    return run


def _summary(times: list[tuple[float, float]], n: int, steps: int) -> dict[str, Any]:
    wall = [w for w, _ in times]
    per_step = statistics.median(wall) / steps
    cpu_per_step = statistics.median(c for _, c in times) / steps
    return {
        "steps": steps,
        "reps": len(times),
        "s_per_step_median": per_step,
        "s_per_step_min": min(wall) / steps,
        "s_per_step_max": max(wall) / steps,
        "agent_steps_per_s": n / per_step,
        "cpu_s_per_step_median": cpu_per_step,
        "agent_steps_per_cpu_s": n / cpu_per_step,
    }


def bench_size(n: int, plan: tuple[int, int, int, int]) -> dict[str, Any]:
    """Engine and loop throughput at n UAVs; engine and loop repetitions are interleaved."""
    e_steps, e_reps, l_steps, l_reps = plan
    base = warmed_engine(n)
    pi, _ = candidate_pairs(base.pos, base.params)
    e_times: list[tuple[float, float]] = []
    l_times: list[tuple[float, float]] = []
    latched: list[int] = []
    for rep in range(max(e_reps, l_reps)):
        if rep < e_reps:
            engine = copy.deepcopy(base)
            step = _engine_steps(engine, e_steps)
            e_times.append(_time(step))
            latched.append(len(engine.latch_keys))
        if rep < l_reps:
            loop = LoopEngine(base)
            l_times.append(_time(_loop_steps(loop, l_steps)))
    engine_s = _summary(e_times, n, e_steps)
    loop_s = _summary(l_times, n, l_steps)
    return {
        "n": n,
        "neighbours": "dense" if n <= DENSE_MAX_N else "kdtree",
        "candidate_pairs_per_uav": len(pi) / n,
        "cpa_latched_pairs_at_start": len(base.latch_keys),
        "cpa_latched_pairs_at_end": int(statistics.median(latched)),
        "engine": engine_s,
        "loop": loop_s,
        "speedup": engine_s["agent_steps_per_s"] / loop_s["agent_steps_per_s"],
        "speedup_cpu": engine_s["agent_steps_per_cpu_s"] / loop_s["agent_steps_per_cpu_s"],
    }


def agreement(n: int, steps: int = 3) -> dict[str, Any]:
    """Max deviation between loop and engine after `steps` steps from the same warmed state."""
    engine = warmed_engine(n)
    loop = LoopEngine(engine)
    for _ in range(steps):
        engine.step()
        loop.step()
    pos, vel = loop.state()
    return {
        "n": n,
        "steps": steps,
        "max_abs_dpos_m": float(np.abs(pos - engine.pos).max()),
        "max_abs_dvel_m_s": float(np.abs(vel - engine.vel).max()),
        "same_latches": set(loop.latched) == {(int(k) // n, int(k) % n) for k in engine.latch_keys},
    }


def paper4_whole_run(reps: int) -> dict[str, Any]:
    sc = load_scenario(PAPER_4)
    simulate(sc)  # warm-up (imports, caches)
    wall: list[float] = []
    cpu: list[float] = []
    steps = 0
    for _ in range(reps):
        c0, w0 = time.process_time(), time.perf_counter()
        steps = simulate(sc).steps
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return {
        "steps": steps,
        "reps": reps,
        "wall_s_median": statistics.median(wall),
        "wall_s_min": min(wall),
        "wall_s_max": max(wall),
        "cpu_s_median": statistics.median(cpu),
        "us_per_step_median": statistics.median(wall) / steps * 1e6,
    }


def dense_vs_kdtree(n: int = 100, t_max: float = 30.0) -> dict[str, Any]:
    """Whole trajectories of a mixed fixed-wing/quadrotor grid scene, dense vs KD-tree pairs."""
    sc = grid_scene(n, quadrotor_every=3, params=PAPER_RULE)
    sc = sc.with_params(sc.params.with_overrides({"t_max": t_max}))
    a, b = simulate(sc, neighbours="dense"), simulate(sc, neighbours="kdtree")
    equal = np.array_equal(a.position, b.position, equal_nan=True) and np.array_equal(
        a.velocity, b.velocity, equal_nan=True
    )
    return {"n": n, "steps": a.steps, "bit_equal": bool(equal)}


def _fmt_rate(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} k"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.engine", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes (no N=3000) and repetitions")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON output (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        print(
            "warning: OPENBLAS_NUM_THREADS is not 1 (the engine should run single-threaded)", file=sys.stderr
        )
    sizes, plan = (QUICK_SIZES, QUICK_PLAN) if args.quick else (SIZES, PLAN)
    load_before = os.getloadavg()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")

    agree = agreement(100)
    print(
        f"engine vs loop, N=100, {agree['steps']} steps: max |Δp| = {agree['max_abs_dpos_m']:.1e} m, "
        f"max |Δv| = {agree['max_abs_dvel_m_s']:.1e} m/s, same CPA latches: {agree['same_latches']}"
    )
    kd = dense_vs_kdtree()
    print(f"dense vs KD-tree pairs, N={kd['n']}, {kd['steps']} steps: bit-equal = {kd['bit_equal']}")
    paper = paper4_whole_run(3 if args.quick else 5)
    print(
        f"paper scenario 4, whole run ({paper['steps']} steps): {paper['wall_s_median']:.3f} s median "
        f"(min {paper['wall_s_min']:.3f}, max {paper['wall_s_max']:.3f}; "
        f"{paper['us_per_step_median']:.0f} µs/step)"
    )

    rows = []
    header = (
        f"{'N':>5} {'pairs':>6} {'pairs/UAV':>9} {'engine':>10} {'spread':>11} {'loop':>9} {'speed-up':>9}"
        f" {'in CPU time':>11}"
    )
    print(
        "\nagent-steps/s (median wall time; spread = min–max of the engine's per-step time, relative;"
        " last column: the speed-up measured in CPU time)"
    )
    print(header)
    for n in sizes:
        row = bench_size(n, plan[n])
        rows.append(row)
        e, lo = row["engine"], row["loop"]
        med = e["s_per_step_median"]
        spread = f"{e['s_per_step_min'] / med:.2f}–{e['s_per_step_max'] / med:.2f}"
        print(
            f"{n:>5} {row['neighbours']:>6} {row['candidate_pairs_per_uav']:>9.1f} "
            f"{_fmt_rate(e['agent_steps_per_s']):>10} {spread:>11} {_fmt_rate(lo['agent_steps_per_s']):>9} "
            f"{row['speedup']:>8.0f}× {row['speedup_cpu']:>10.0f}×",
            flush=True,
        )

    speedup = {r["n"]: r["speedup"] for r in rows}
    targets = {
        "speedup_n100_ge_10": speedup.get(100, 0.0) >= 10,
        "speedup_n1000_ge_100": speedup.get(1000, 0.0) >= 100,
        "paper4_whole_run_lt_1s": paper["wall_s_median"] < 1.0,
        "dense_equals_kdtree": kd["bit_equal"],
    }
    print("\ntargets: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in targets.items()))
    load_after = os.getloadavg()
    print(f"load average before {load_before[0]:.1f}, after {load_after[0]:.1f} (2 cores; shared machine)")

    result = {
        "benchmark": "benchmarks.engine",
        "started": started,
        "quick": args.quick,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
            "loadavg_before": load_before,
            "loadavg_after": load_after,
        },
        "definition": "agent-steps/s = N × steps/s; median over repetitions of a fixed number of steps",
        "sizes": rows,
        "paper4_whole_run": paper,
        "engine_vs_loop": agree,
        "dense_vs_kdtree": kd,
        "targets": targets,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0 if all(targets.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
