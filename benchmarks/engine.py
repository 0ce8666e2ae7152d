"""Engine throughput side by side: agent-steps/s (N × steps/s) of the NumPy engine, the compiled
engine and a plain per-UAV Python loop, both avoidance rules, ratios from the same run.

Usage: ``OPENBLAS_NUM_THREADS=1 nice -n 10 python -m benchmarks.engine [--quick] [--out FILE]``

All run the full model (flocking, avoidance rule, constraints, arrival check) from the same state:
generated grid scenes (`benchmarks.scenes`) at t = 5 s, where inter-swarm threats are active
(N = 10: two swarms of 5). The NumPy engine (`Engine.step`, path "numpy") uses its default
neighbour search (dense up to `DENSE_MAX_N`, KD-tree above); the compiled engine (`Engine.advance`,
path "compiled") flies the steps up to the next possible arrival in one compiled call with dense
pairs or a cell list; the loop (paper rule only) visits all N−1 others per UAV. Each figure is the
median over repetitions of a fixed number of steps after warm-up; the machine is shared, so the
spread (min–max) and the load average are recorded as well. Also reported: the whole-run time of
paper scenario 4 on both paths (the compiled one warm, and cold in a fresh process), the
engine/loop agreement and the bit-equality of the paths.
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

from benchmarks import cstep
from benchmarks.baseline_loop import LoopEngine
from benchmarks.scenes import grid_scene
from zenswarm import compiled
from zenswarm.engine import DENSE_MAX_N, Engine, Neighbours, candidate_pairs, simulate
from zenswarm.params import PAPER_METHOD, Params
from zenswarm.scenario import Scenario, load_scenario

PAPER_RULE = Params().with_overrides(PAPER_METHOD, source="benchmark")
"""The baseline loop implements the paper's rule, so both sides fly it."""
VO_RULE = Params().with_overrides({"avoidance": "vo"}, source="benchmark")
RULES = {"paper": PAPER_RULE, "vo": VO_RULE}

ROOT = Path(__file__).resolve().parents[1]
PAPER_4 = ROOT / "scenarios" / "paper-4.toml"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "engine.json"

SIZES = (10, 30, 100, 300, 1000, 3000, 10000)
# per repetition, steps timed and repetitions: (NumPy steps, reps, loop steps, loop reps, compiled steps)
PLAN = {
    10: (300, 7, 30, 5, 3000),
    30: (200, 7, 10, 5, 2000),
    100: (100, 7, 2, 5, 1000),
    300: (50, 5, 1, 3, 300),
    1000: (20, 5, 1, 3, 100),
    3000: (10, 3, 1, 1, 40),
    10000: (3, 3, 0, 0, 12),
}
C_STEPS = {10: 3000, 30: 2000, 100: 500, 300: 100, 1000: 20, 3000: 4, 10000: 1}
"""Steps per repetition of the C step (dense pairs, O(N²) per step), paper rule only."""
COMPILED_DENSE_MAX_N = 1000
"""The compiled engine on dense pairs too (the C step's pair set) up to this N."""
QUICK_SIZES = (10, 30, 100, 300, 1000)
QUICK_PLAN = {n: (max(e // 2, 5), 3, ls, min(lr, 2), max(c // 2, 5)) for n, (e, _, ls, lr, c) in PLAN.items()}


def scene(n: int, rule: str = "paper") -> tuple[Scenario, int]:
    """The scenario for size n and its number of warm-up steps."""
    return grid_scene(n, swarm_size=5 if n < 30 else 10, params=RULES[rule]), 50


def warmed_engine(
    n: int, neighbours: Neighbours = "auto", rule: str = "paper", path: str = "numpy"
) -> Engine:
    sc, warm = scene(n, rule)
    engine = Engine(sc, neighbours, path)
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


def _compiled_steps(engine: Engine, steps: int) -> Callable[[], None]:
    def run() -> None:
        done = 0
        while done < steps and not engine.done:
            done += engine.advance(steps - done)
        if done != steps:
            raise RuntimeError(f"the scene ended after {done} of {steps} steps")

    return run


def _c_steps(base: Engine, steps: int) -> Callable[[], None]:
    state = cstep.CStep(base)

    def run() -> None:
        if state.run(steps) != steps:
            raise RuntimeError("the scene ended early in the C step")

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


def bench_size(n: int, plan: tuple[int, int, int, int, int], rule: str) -> dict[str, Any]:
    """NumPy engine, compiled engine and loop throughput at n UAVs, repetitions interleaved."""
    e_steps, e_reps, l_steps, l_reps, c_steps = plan
    if rule != "paper":
        l_reps = 0
    base = warmed_engine(n, rule=rule)
    pi, _ = candidate_pairs(base.pos, base.params)
    e_times: list[tuple[float, float]] = []
    c_times: list[tuple[float, float]] = []
    l_times: list[tuple[float, float]] = []
    latched: list[int] = []
    has_compiled = compiled.available()
    if has_compiled:  # compile (or load the cache) before timing
        _compiled_steps(copy.deepcopy(base), 2)()
    has_c = rule == "paper" and cstep.available()
    cc_steps = min(C_STEPS.get(n, 1), base.max_steps - base.step_count)
    cd_steps = min(c_steps, base.max_steps - base.step_count)
    dense_too = has_compiled and has_c and DENSE_MAX_N < n <= COMPILED_DENSE_MAX_N
    cc_times: list[tuple[float, float]] = []
    cd_times: list[tuple[float, float]] = []
    if dense_too:
        warm = copy.deepcopy(base)
        warm.neighbours = "dense"
        _compiled_steps(warm, 2)()
    for rep in range(max(e_reps, l_reps)):
        if rep < e_reps:
            engine = copy.deepcopy(base)
            engine.path = "numpy"
            e_times.append(_time(_engine_steps(engine, e_steps)))
            latched.append(len(engine.latch_keys))
            if has_compiled:
                engine = copy.deepcopy(base)
                engine.path = "compiled"
                c_times.append(_time(_compiled_steps(engine, cd_steps)))
            if has_c:
                cc_times.append(_time(_c_steps(base, cc_steps)))
            if dense_too:
                engine = copy.deepcopy(base)
                engine.path, engine.neighbours = "compiled", "dense"
                cd_times.append(_time(_compiled_steps(engine, cd_steps)))
        if rep < l_reps:
            loop = LoopEngine(base)
            l_times.append(_time(_loop_steps(loop, l_steps)))
    engine_s = _summary(e_times, n, e_steps)
    out: dict[str, Any] = {
        "n": n,
        "rule": rule,
        "neighbours": "dense" if n <= DENSE_MAX_N else "kdtree",
        "compiled_neighbours": "dense" if n <= DENSE_MAX_N else "cells",
        "candidate_pairs_per_uav": len(pi) / n,
        "cpa_latched_pairs_at_start": len(base.latch_keys),
        "cpa_latched_pairs_at_end": int(statistics.median(latched)),
        "engine": engine_s,
    }
    if c_times:
        out["compiled"] = _summary(c_times, n, min(c_steps, base.max_steps - base.step_count))
        out["compiled_over_numpy"] = out["compiled"]["agent_steps_per_s"] / engine_s["agent_steps_per_s"]
    if cc_times:
        out["c"] = _summary(cc_times, n, cc_steps)
        if c_times:
            out["compiled_over_c"] = out["compiled"][CLOCK] / out["c"][CLOCK]
        if cd_times:
            out["compiled_dense"] = _summary(cd_times, n, cd_steps)
            out["compiled_dense_over_c"] = out["compiled_dense"][CLOCK] / out["c"][CLOCK]
        elif n <= DENSE_MAX_N and c_times:
            out["compiled_dense_over_c"] = out["compiled_over_c"]  # the compiled engine is dense here
    if l_times:
        loop_s = _summary(l_times, n, l_steps)
        out["loop"] = loop_s
        out["speedup"] = engine_s["agent_steps_per_s"] / loop_s["agent_steps_per_s"]
        out["speedup_cpu"] = engine_s["agent_steps_per_cpu_s"] / loop_s["agent_steps_per_cpu_s"]
        if c_times:
            out["compiled_over_loop"] = out["compiled"]["agent_steps_per_s"] / loop_s["agent_steps_per_s"]
    return out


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


def c_agreement(n: int = 30, steps: int = 20) -> dict[str, Any] | None:
    """Max deviation between the C step and the NumPy engine after `steps` steps from the same state."""
    if not cstep.available():
        return None
    engine = warmed_engine(n, path="numpy")
    c = cstep.CStep(engine)
    for _ in range(steps):
        engine.step()
    c.run(steps)
    return {
        "n": n,
        "steps": steps,
        "max_abs_dpos_m": float(np.abs(c.pos - engine.pos).max()),
        "max_abs_dvel_m_s": float(np.abs(c.vel - engine.vel).max()),
        "same_latches": bool(np.array_equal(c.latch_keys, np.sort(engine.latch_keys))),
    }


def paper4_whole_run(reps: int, path: str) -> dict[str, Any]:
    sc = load_scenario(PAPER_4)
    simulate(sc, path=path)  # warm-up (imports, caches, compilation)
    wall: list[float] = []
    cpu: list[float] = []
    steps = 0
    for _ in range(reps):
        c0, w0 = time.process_time(), time.perf_counter()
        steps = simulate(sc, path=path).steps
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return {
        "path": path,
        "steps": steps,
        "reps": reps,
        "wall_s_median": statistics.median(wall),
        "wall_s_min": min(wall),
        "wall_s_max": max(wall),
        "cpu_s_median": statistics.median(cpu),
        "us_per_step_median": statistics.median(wall) / steps * 1e6,
    }


COLD = """
import time
t0 = time.perf_counter()
from zenswarm.engine import simulate
from zenswarm.scenario import load_scenario
t1 = time.perf_counter()
simulate(load_scenario({path!r}), path="compiled")
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def paper4_fresh_process() -> dict[str, Any]:
    """Import time and the first whole run of paper scenario 4 in a fresh process (the compiled
    step loaded from numba's on-disk cache), as `zenswarm simulate` pays them."""
    import subprocess

    out = subprocess.run(
        [sys.executable, "-c", COLD.format(path=str(PAPER_4))], capture_output=True, text=True, check=True
    )
    imp, run = (float(x) for x in out.stdout.split())
    return {"import_s": imp, "first_run_s": run}


def _same(a: Any, b: Any) -> bool:
    return bool(
        np.array_equal(a.position, b.position, equal_nan=True)
        and np.array_equal(a.velocity, b.velocity, equal_nan=True)
        and a.arrival_time == b.arrival_time
    )


def dense_vs_kdtree(n: int = 100, t_max: float = 30.0) -> dict[str, Any]:
    """Whole trajectories of a mixed fixed-wing/quadrotor grid scene: dense vs KD-tree pairs (NumPy),
    and the compiled path (dense and cell-list pairs) against the NumPy one, for both rules."""
    out: dict[str, Any] = {"n": n}
    for rule, params in RULES.items():
        sc = grid_scene(n, quadrotor_every=3, params=params)
        sc = sc.with_params(sc.params.with_overrides({"t_max": t_max}))
        a = simulate(sc, neighbours="dense", path="numpy")
        out["steps"] = a.steps
        out[f"{rule}_dense_equals_kdtree"] = _same(a, simulate(sc, neighbours="kdtree", path="numpy"))
        if compiled.available():
            out[f"{rule}_compiled_equals_numpy"] = _same(a, simulate(sc, path="compiled")) and _same(
                a, simulate(sc, neighbours="dense", path="compiled")
            )
    out["bit_equal"] = all(v for k, v in out.items() if k.endswith(("kdtree", "numpy")))
    return out


def _fmt_rate(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} k"


CLOCK = "agent_steps_per_s"
"""The figure the table prints and the targets use: "agent_steps_per_s" (wall) or, with --cpu,
"agent_steps_per_cpu_s" (each implementation is single-threaded; on a loaded machine CPU time is
the fairer figure)."""


def _rate(row: dict[str, Any], key: str) -> float:
    return float(row[key][CLOCK]) if key in row else 0.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.engine", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes (N ≤ 1000) and repetitions")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON output (default {DEFAULT_OUT})")
    ap.add_argument("--sizes", type=int, nargs="+", help="only these N (of the plan)")
    ap.add_argument("--cpu", action="store_true", help="rates per CPU second instead of per wall second")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = "agent_steps_per_cpu_s" if args.cpu else "agent_steps_per_s"
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        print(
            "warning: OPENBLAS_NUM_THREADS is not 1 (the engine should run single-threaded)", file=sys.stderr
        )
    sizes, plan = (QUICK_SIZES, QUICK_PLAN) if args.quick else (SIZES, PLAN)
    if args.sizes:
        sizes = tuple(n for n in args.sizes if n in plan)
    load_before = os.getloadavg()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    print(f"compiled step: numba {_numba_version() or 'not installed'}")

    agree = agreement(100)
    print(
        f"engine vs loop, N=100, {agree['steps']} steps: max |Δp| = {agree['max_abs_dpos_m']:.1e} m, "
        f"max |Δv| = {agree['max_abs_dvel_m_s']:.1e} m/s, same CPA latches: {agree['same_latches']}"
    )
    c_agree = c_agreement()
    if c_agree is None:
        print(f"C step: skipped ({cstep.why_not})")
    else:
        print(
            f"C step vs NumPy engine, N={c_agree['n']}, {c_agree['steps']} steps: "
            f"max |Δp| = {c_agree['max_abs_dpos_m']:.1e} m, "
            f"max |Δv| = {c_agree['max_abs_dvel_m_s']:.1e} m/s, "
            f"same CPA latches: {c_agree['same_latches']}"
        )
    kd = dense_vs_kdtree()
    print(
        f"bit-equality, N={kd['n']}, {kd['steps']} steps: "
        + ", ".join(f"{k} {v}" for k, v in kd.items() if isinstance(v, bool))
    )
    papers = [paper4_whole_run(3 if args.quick else 5, "numpy")]
    if compiled.available():
        papers.append(paper4_whole_run(3 if args.quick else 5, "compiled"))
    for paper in papers:
        print(
            f"paper scenario 4, whole run ({paper['steps']} steps), {paper['path']}: "
            f"{paper['wall_s_median']:.3f} s median "
            f"(min {paper['wall_s_min']:.3f}, max {paper['wall_s_max']:.3f}; "
            f"{paper['us_per_step_median']:.0f} µs/step)"
        )
    fresh = paper4_fresh_process() if compiled.available() else None
    if fresh is not None:
        print(
            f"paper scenario 4 in a fresh process (compiled, cached): import {fresh['import_s']:.2f} s, "
            f"first run {fresh['first_run_s']:.2f} s"
        )

    rows = []
    print(
        f"\nagent-steps per {'CPU' if args.cpu else 'wall'} second (median; spread = min–max of the"
        " compiled per-step time, relative; ratios from the same run; the loop flies the paper rule only)"
    )
    print(
        f"{'N':>6} {'rule':>5} {'pairs/UAV':>9} {'NumPy':>9} {'compiled':>9} {'spread':>10} {'loop':>8}"
        f" {'comp/NumPy':>10} {'comp/loop':>9} {'NumPy/loop':>10}"
    )
    for n in sizes:
        for rule in RULES:
            row = bench_size(n, plan[n], rule)
            rows.append(row)
            c = row.get("compiled")
            med = c["s_per_step_median"] if c else 1.0
            spread = f"{c['s_per_step_min'] / med:.2f}–{c['s_per_step_max'] / med:.2f}" if c else "-"
            print(
                f"{n:>6} {rule:>5} {row['candidate_pairs_per_uav']:>9.1f} "
                f"{_fmt_rate(_rate(row, 'engine')):>9} "
                f"{_fmt_rate(_rate(row, 'compiled')):>9} {spread:>10} "
                f"{_fmt_rate(_rate(row, 'loop')) if 'loop' in row else '-':>8} "
                f"{row.get('compiled_over_numpy', 0):>9.1f}× "
                f"{row.get('compiled_over_loop', 0):>8.0f}× {row.get('speedup', 0):>9.1f}×",
                flush=True,
            )

    c_rows = [r for r in rows if "c" in r]
    if c_rows:
        print(
            "\nthe C step (benchmarks/c/step.c, paper rule, dense pairs: all N−1 others per UAV) beside"
            f" the compiled engine, agent-steps per {'CPU' if args.cpu else 'wall'} second"
        )
        print(f"{'N':>6} {'C':>9} {'compiled':>9} {'comp/C':>8} {'comp dense':>10} {'dense/C':>8}")
        for r in c_rows:
            dense = r.get("compiled_dense", r.get("compiled") if r["n"] <= DENSE_MAX_N else None)
            print(
                f"{r['n']:>6} {_fmt_rate(_rate(r, 'c')):>9} {_fmt_rate(_rate(r, 'compiled')):>9} "
                f"{r.get('compiled_over_c', 0):>7.2f}× "
                f"{_fmt_rate(float(dense[CLOCK])) if dense else '-':>10} "
                f"{r['compiled_dense_over_c']:>7.2f}×"
                if "compiled_dense_over_c" in r
                else f"{r['n']:>6} {_fmt_rate(_rate(r, 'c')):>9} {_fmt_rate(_rate(r, 'compiled')):>9} "
                f"{r.get('compiled_over_c', 0):>7.2f}× {'-':>10} {'-':>8}",
                flush=True,
            )

    def rate(n: int, rule: str) -> float:
        return next((_rate(r, "compiled") for r in rows if r["n"] == n and r["rule"] == rule), 0.0)

    targets: dict[str, bool] = {
        "compiled_n10_ge_2M": rate(10, "paper") >= 2e6,
        "compiled_n100_ge_1M": rate(100, "paper") >= 1e6,
        "compiled_n1000_ge_0.5M": rate(1000, "paper") >= 0.5e6,
        "vo_within_3x_of_paper": all(
            rate(n, "vo") * 3 >= rate(n, "paper") for n in sizes if rate(n, "paper") > 0
        ),
        "paper4_whole_run_lt_1s": papers[-1]["wall_s_median"] < 1.0,
        "paths_bit_equal": kd["bit_equal"],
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
            "numba": _numba_version(),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
            "loadavg_before": load_before,
            "loadavg_after": load_after,
        },
        "definition": "agent-steps/s = N × steps/s; median over repetitions of a fixed number of steps",
        "table_clock": CLOCK,
        "sizes": rows,
        "paper4_whole_run": papers,
        "paper4_fresh_process": fresh,
        "engine_vs_loop": agree,
        "c_vs_engine": c_agree,
        "bit_equality": kd,
        "targets": targets,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0 if all(targets.values()) else 1


def _numba_version() -> str | None:
    try:
        import numba
    except ImportError:
        return None
    return str(numba.__version__)


if __name__ == "__main__":
    raise SystemExit(main())
