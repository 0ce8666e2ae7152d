"""Optimizer throughput benchmark: simulations and agent-steps per second, optimizer share of wall time.

    python -m benchmarks.optimize [--generations 10] [--full] [--workers 2]

1. A model.md §4.3 run (w1..w4, single-swarm scenes, M = 5, λ = 8, seed 1) for `--generations`
   generations (`--full`: 100, the spec's budget) through `zenswarm.optimize.runner.run`, with the
   time split of its history: optimizer (ask/tell/bookkeeping), evaluation (pool), checkpoint.
2. One generation's worth of 9-UAV scenes (8 candidates × 5 scenes of N = 9, 1000 steps) through the
   same pool and batched evaluator: agent-steps/s over wall time and per CPU-second of the workers.

Prints the figures and writes benchmarks/results/optimize.json. The machine is shared: the load
average is recorded, and CPU-second figures are given beside wall-clock ones. Not a timed test.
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


def _run_43(generations: int, workers: int) -> dict[str, Any]:
    from zenswarm.optimize.runner import RunConfig, read_history, run
    from zenswarm.optimize.space import WEIGHTS

    cfg = RunConfig(names=WEIGHTS, base={}, x0=(0.5,) * 4, popsize=8, scenes=5, mix="single", seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run(cfg, Path(tmp), generations=generations, workers=workers, progress=False, log=lambda _m: None)
        wall = time.perf_counter() - t0
        hist = read_history(Path(tmp))
    w = [h["wall"] for h in hist]
    total = sum(x["total_s"] for x in w)
    evals = sum(x["evaluation_s"] for x in w)
    steps = sum(h["agent_steps"] for h in hist)
    sims = hist[-1]["simulations"]
    return {
        "config": "model.md §4.3: w1..w4, single-swarm scenes, M=5, popsize 8, seed 1",
        "generations": len(hist),
        "wall_s_including_startup": wall,
        "generation_wall_s_mean": total / len(hist),
        "projected_100_generations_s": total / len(hist) * 100 + (wall - total),
        "simulations": sims,
        "simulations_per_s": sims / total,
        "agent_steps": steps,
        "agent_steps_per_s": steps / total,
        "agent_steps_per_worker_cpu_s": steps / max(sum(x.get("worker_cpu_s", 0.0) for x in w), 1e-9),
        "share": {
            "optimizer": sum(x["optimizer_s"] for x in w) / total,
            "evaluation": evals / total,
            "checkpoint_and_io": sum(x["checkpoint_s"] for x in w) / total,
        },
        "worker_time_s": {
            "simulation": sum(x["worker_sim_s"] for x in w),
            "scoring": sum(x["worker_score_s"] for x in w),
        },
        "best_J_last": hist[-1]["best"],
    }


def _nine_uav(workers: int) -> dict[str, Any]:
    import numpy as np

    from zenswarm.optimize.runner import TaskResult, _scenes_task, worker_pool
    from zenswarm.optimize.scenes import Scene, single_swarm_scene
    from zenswarm.optimize.space import WEIGHTS, Space
    from zenswarm.params import Params

    scenes = [
        Scene("single", i, 77, single_swarm_scene(np.random.default_rng(77 + i), name=f"n9-{i}", n_uavs=9))
        for i in range(5)
    ]
    space = Space(WEIGHTS, Params())
    rng = np.random.default_rng(5)
    cands = [space.params(rng.uniform(0.3, 0.9, 4)) for _ in range(8)]
    with worker_pool(workers) as pool:
        if pool is not None:  # warm the workers (imports) outside the timing
            list(pool.map(_scenes_task, [(cands[0], scenes[:1])] * workers))
        t0 = time.perf_counter()
        tasks = [(c, scenes) for c in cands]
        outs: list[TaskResult] = (
            list(pool.map(_scenes_task, tasks)) if pool else [_scenes_task(t) for t in tasks]
        )
        wall = time.perf_counter() - t0
    steps = sum(o.stats.agent_steps for o in outs)
    cpu = sum(o.stats.cpu_s for o in outs)
    calls = sum(o.stats.calls for o in outs)
    return {
        "config": "8 candidates × 5 single-swarm scenes of 9 UAVs (45 UAVs per decide call), 1000 steps",
        "wall_s": wall,
        "simulations_per_s": 40 / wall,
        "agent_steps": steps,
        "agent_steps_per_s": steps / wall,
        "agent_steps_per_worker_cpu_s": steps / cpu,
        "decide_calls": calls,
        "cpu_us_per_decide_call": cpu / calls * 1e6,
        "uavs_per_call": steps / calls,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--full", action="store_true", help="run the full 100 generations")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    load0 = os.getloadavg()
    nine = _nine_uav(args.workers)
    run43 = _run_43(100 if args.full else args.generations, args.workers)
    doc = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_avg_before": load0,
            "load_avg_after": os.getloadavg(),
        },
        "workers": args.workers,
        "nine_uav_generation": nine,
        "section_4_3_run": run43,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"load average {load0[0]:.1f} before, {doc['machine']['load_avg_after'][0]:.1f} after (2 cores)")
    print(
        f"9-UAV generation: {nine['agent_steps_per_s'] / 1e3:.0f} k agent-steps/s wall, "
        f"{nine['agent_steps_per_worker_cpu_s'] / 1e3:.0f} k per worker CPU-s, "
        f"{nine['simulations_per_s']:.1f} simulations/s, "
        f"{nine['cpu_us_per_decide_call']:.0f} µs CPU per call "
        f"({nine['uavs_per_call']:.0f} UAVs)"
    )
    s = run43["share"]
    print(
        f"§4.3 run, {run43['generations']} generations: {run43['generation_wall_s_mean']:.2f} s/generation, "
        f"{run43['agent_steps_per_s'] / 1e3:.0f} k agent-steps/s, "
        f"{run43['simulations_per_s']:.1f} simulations/s; optimizer {s['optimizer']:.2%}, "
        f"evaluation {s['evaluation']:.1%}, checkpoint {s['checkpoint_and_io']:.2%}; "
        f"100 generations ≈ {run43['projected_100_generations_s']:.0f} s"
    )
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
