"""Optimizer throughput benchmark: simulations and agent-steps per second, optimizer share of wall time.

    python -m benchmarks.optimize [--generations 10] [--full] [--workers 2]

1. A real optimisation on 9-UAV scenes: docs/spec/model.md §4.3 set-up (w1..w4, λ = 8, M = 5 single-swarm
   scenes of 100 s) with N fixed at 9, 10 generations through `zenswarm.optimize.runner.run`
   (360 UAVs per generation, stacked across candidates and split over the workers); and the same
   with M = 40 scenes (2880 UAVs per generation), to show how throughput grows with the stack.
2. The §4.3 run itself (docs/spec/model.md; N ~ U{3..9}, seed 1) for `--generations` generations (`--full`:
   the spec's budget; the wall time is then measured, not projected), with the time split of its
   history: optimizer (ask/tell/bookkeeping), evaluation (pool), checkpoint. Early stopping is off
   (`patience = 0`) so that the budget is really flown; with the spec's rule (20 generations without a
   better best J) this seed stops after 25 generations.

Prints the figures and writes benchmarks/results/optimize.json. The machine is shared: the load
average is recorded before and after every part, and CPU-second figures are given beside wall-clock
ones. Not a timed test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results" / "optimize.json"


def _run(
    generations: int, workers: int, scenes: int, n_uavs: int | None, label: str, patience: int = 0
) -> dict[str, Any]:
    from zenswarm.optimize.checkpoint import read_history
    from zenswarm.optimize.config import RunConfig
    from zenswarm.optimize.runner import run
    from zenswarm.optimize.space import WEIGHTS

    cfg = RunConfig(
        names=WEIGHTS,
        base={},
        x0=(0.5,) * 4,
        popsize=8,
        scenes=scenes,
        mix="single",
        seed=1,
        n_uavs=n_uavs,
        patience=patience,
    )
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run(cfg, Path(tmp), generations=generations, workers=workers, progress=False, log=lambda _m: None)
        wall = time.perf_counter() - t0
        hist = read_history(Path(tmp))
    w = [h["wall"] for h in hist]
    total = sum(x["total_s"] for x in w)
    evals = sum(x["evaluation_s"] for x in w)
    steps = sum(h["agent_steps"] for h in hist)
    calls = sum(h["work"]["decide_calls"] for h in hist)
    sim_cpu = sum(x["worker_cpu_s"] for x in w)
    sims = hist[-1]["simulations"]
    return {
        "config": label,
        "patience": patience,
        "stop": hist[-1]["stop"],
        "generations": len(hist),
        "wall_s_including_startup": wall,
        "generation_wall_s_mean": total / len(hist),
        "projected_100_generations_s": total / len(hist) * 100 + (wall - total),
        "simulations": sims,
        "simulations_per_s": sims / total,
        "agent_steps": steps,
        "agent_steps_per_s": steps / total,
        "agent_steps_per_simulation_cpu_s": steps / max(sim_cpu, 1e-9),
        "uavs_per_decide_call": steps / max(calls, 1),
        "decide_calls_per_generation": calls / len(hist),
        "share": {
            "optimizer": sum(x["optimizer_s"] for x in w) / total,
            "evaluation": evals / total,
            "checkpoint_and_io": sum(x["checkpoint_s"] for x in w) / total,
        },
        "worker_time_s": {
            "simulation_wall": sum(x["worker_sim_s"] for x in w),
            "simulation_cpu": sim_cpu,
            "scoring_wall": sum(x["worker_score_s"] for x in w),
        },
        "best_J_last": hist[-1]["best"],
        "load_avg_before": load0,
        "load_avg_after": os.getloadavg(),
    }


def _line(name: str, r: dict[str, Any]) -> str:
    s = r["share"]
    return (
        f"{name}: {r['generations']} generations, {r['generation_wall_s_mean']:.2f} s/generation, "
        f"{r['agent_steps_per_s'] / 1e3:.0f} k agent-steps/s wall "
        f"({r['agent_steps_per_simulation_cpu_s'] / 1e3:.0f} k per simulation CPU-s, "
        f"{r['uavs_per_decide_call']:.0f} UAVs per decide call), {r['simulations_per_s']:.1f} simulations/s; "
        f"optimizer {s['optimizer']:.3%}, checkpoint {s['checkpoint_and_io']:.2%}; "
        f"wall incl. start-up {r['wall_s_including_startup']:.0f} s "
        f"(100 generations ≈ {r['projected_100_generations_s']:.0f} s); "
        f"load {r['load_avg_before'][0]:.1f} → {r['load_avg_after'][0]:.1f}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--full", action="store_true", help="run the full 100 generations")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    load0 = os.getloadavg()
    nine = _run(10, args.workers, 5, 9, "§4.3 set-up with N = 9: w1..w4, λ = 8, M = 5 scenes of 100 s")
    nine40 = _run(5, args.workers, 40, 9, "N = 9, λ = 8, M = 40 scenes of 100 s (2880 UAVs per generation)")
    gens = 100 if args.full else args.generations
    run43 = _run(
        gens,
        args.workers,
        5,
        None,
        "docs/spec/model.md §4.3: w1..w4, single-swarm scenes, M=5, popsize 8, seed 1",
    )
    doc = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_avg_before": load0,
            "load_avg_after": os.getloadavg(),
        },
        "workers": args.workers,
        "nine_uav_run": nine,
        "nine_uav_run_m40": nine40,
        "section_4_3_run": run43,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"{args.workers} workers, {os.cpu_count()} CPUs (shared machine; load averages per part)")
    print(_line("9-UAV §4.3 run", nine))
    print(_line("9-UAV run, M = 40", nine40))
    print(_line("§4.3 run", run43))
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
