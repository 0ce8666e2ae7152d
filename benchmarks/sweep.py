"""Sweep throughput: agent-steps per second of `zenswarm sweep` on a grid of small scenes.

    python -m benchmarks.sweep [--workers 2] [--values 5] [--out FILE]
    python -m benchmarks.sweep --links imperfect [--battery 20] [--workers 2] [--out FILE]

Perfect links (default). The grid: the paper's four scenes (6–9 UAVs, the paper rule, about 1550
steps each) × w1 × w2 × k with `--values` values each (5: 125 points, 500 runs, about 5 M
agent-steps), one seed. w1, w2 and k are per-row gains, so every run of a task shares one stacked
fleet. Timed end to end through
`zenswarm.sweep.execute.execute` into a fresh folder: plan written, the spawn pool started, every
run flown and scored with the metrics of metrics.json, every row appended to results.csv (no
figures). agent-steps = Σ over runs of UAVs flying × steps. Also reported: agent-steps per CPU
second of the workers (simulation and metrics; what the cores give when they are free) and the
simulation's share. The machine is shared: the load average is recorded before and after, and the
workers' CPU share of the cores. Target: ≥ 1 M agent-steps/s end to end on the 2-core VM.

`--links imperfect`: the paper's four scenes and `--battery` generated encounters (seed 0), the
paper rule and vo, at 1 s ± 0.2 s delay, 10 % loss, 1 m noise, 100 m range, constant-velocity
prediction, one seed: every run's links differ from perfect, so each UAV decides from its own view
(`zenswarm.views`), stacked across scenes (`batch._run_comm_stack`). For comparison it also flies the
first `--reference` of those runs one by one with `zenswarm simulate`'s engine (the path such runs
took before they stacked): agent-steps per CPU second of the simulation, both ways.

Prints the figures and writes benchmarks/results/sweep.json (sweep-imperfect.json). Not a timed test.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "sweep.json"
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TARGET = 1_000_000.0


def sweep_toml(values: int) -> str:
    def spread(lo: float, hi: float) -> str:
        return ", ".join(repr(lo + (hi - lo) * i / max(values - 1, 1)) for i in range(values))

    scenes = ", ".join(f'"{(SCENARIOS / f"paper-{n}.toml").as_posix()}"' for n in (1, 2, 3, 4))
    return (
        f"scenarios = [{scenes}]\nseeds = [0]\n[grid]\n"
        f"w1 = [{spread(200.0, 600.0)}]\nw2 = [{spread(0.1, 0.4)}]\nk = [{spread(10.0, 30.0)}]\n"
    )


def imperfect_toml(battery: int) -> str:
    scenes = ", ".join(f'"{(SCENARIOS / f"paper-{n}.toml").as_posix()}"' for n in (1, 2, 3, 4))
    return (
        f"scenarios = [{scenes}]\nbattery = {{ count = {battery}, seed = 0 }}\nseeds = [0]\n[grid]\n"
        'avoidance = ["paper", "vo"]\ndelay = [1.0]\ndelay_jitter = [0.2]\nloss = [0.1]\nnoise = [1.0]\n'
        'range = [100.0]\nprediction = ["constant_velocity"]\n'
    )


def reference(plan: Any, count: int) -> dict[str, Any]:
    """The first `count` runs of `plan` one by one in `simulate`: agent-steps per CPU second."""
    from zenswarm.engine import simulate

    steps, c0 = 0, time.process_time()
    for run in plan.runs[:count]:
        tr = simulate(run.scenario)
        steps += int(np.isfinite(tr.position[1:, :, 0]).sum())  # UAVs flying, summed over steps
    cpu = time.process_time() - c0
    return {"runs": count, "agent_steps": steps, "cpu_s": cpu, "agent_steps_per_cpu_s": steps / cpu}


def measure(workers: int, toml: str) -> dict[str, Any]:
    from zenswarm.sweep.execute import execute, make_tasks
    from zenswarm.sweep.plan import load_sweep

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(toml, encoding="utf-8")
        plan = load_sweep(path)
        tasks = make_tasks(plan.runs, workers)
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        outcome, rows = execute(
            plan, Path(tmp) / "out", workers=workers, stream=io.StringIO(), log=lambda _m: None
        )
        wall = time.perf_counter() - t0
        load1 = os.getloadavg()
    assert outcome.failed == 0, outcome.errors
    assert len(rows) == len(plan.runs)
    s = outcome.stats
    return {
        "scenes": [sc.name for sc in plan.scenes],
        "grid": plan.grid,
        "runs": len(plan.runs),
        "workers": workers,
        "tasks": len(tasks),
        "uavs_per_task": [sum(len(r.scenario.uavs) for r in t) for t in tasks],
        "agent_steps": s.agent_steps,
        "wall_s": wall,
        "agent_steps_per_s": s.agent_steps / wall,
        "runs_per_s": len(plan.runs) / wall,
        "simulation_wall_s_summed_over_workers": s.wall_s,
        "simulation_agent_steps_per_s_per_worker": s.agent_steps / s.wall_s if s.wall_s else None,
        "simulation_cpu_s": s.cpu_s,
        "worker_cpu_s": outcome.cpu_s,
        "agent_steps_per_worker_cpu_s": s.agent_steps / outcome.cpu_s if outcome.cpu_s else None,
        "decide_calls": s.calls,
        "loadavg_before": load0,
        "loadavg_after": load1,
        "plan": plan,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--values", type=int, default=5, help="values per grid key (3 keys; 5: 500 runs)")
    parser.add_argument("--links", choices=("perfect", "imperfect"), default="perfect")
    parser.add_argument("--battery", type=int, default=20, help="imperfect: generated encounters")
    parser.add_argument("--reference", type=int, default=4, help="imperfect: runs flown one by one")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    imperfect = args.links == "imperfect"
    r = measure(args.workers, imperfect_toml(args.battery) if imperfect else sweep_toml(args.values))
    plan = r.pop("plan")
    if imperfect:
        r["one_by_one"] = reference(plan, args.reference)
    out = args.out or (RESULTS.with_name("sweep-imperfect.json") if imperfect else RESULTS)
    doc = {
        "benchmark": "sweep" + ("-imperfect" if imperfect else ""),
        "date": time.strftime("%Y-%m-%d"),
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "target_agent_steps_per_s": None if imperfect else TARGET,
        "result": r,
        "pass": imperfect or r["agent_steps_per_s"] >= TARGET,
    }
    verdict = "pass" if doc["pass"] else "FAIL"
    per_cpu = r["agent_steps_per_worker_cpu_s"] or 0.0
    print(
        f"sweep: {r['runs']} runs of {', '.join(r['scenes'])} ({r['tasks']} stacked tasks, "
        f"{r['workers']} workers) in {r['wall_s']:.2f} s end to end\n"
        f"  {r['agent_steps']:,} agent-steps: {r['agent_steps_per_s'] / 1e6:.3f} M agent-steps/s "
        + ("" if imperfect else f"(target >= {TARGET / 1e6:.0f} M: {verdict})")
        + f"; {r['runs_per_s']:.2f} runs/s\n"
        f"  per CPU second of the workers (simulation and metrics): {per_cpu / 1e6:.2f} M agent-steps; "
        f"CPU share {r['worker_cpu_s'] / (r['wall_s'] * r['workers']):.0%} of {r['workers']} cores\n"
        f"  load average {r['loadavg_before'][0]:.1f} before, {r['loadavg_after'][0]:.1f} after (shared)"
    )
    if imperfect:
        ref = r["one_by_one"]
        stacked = r["agent_steps"] / r["simulation_cpu_s"] / 1e6
        single = ref["agent_steps_per_cpu_s"] / 1e6
        print(
            f"  simulation per CPU second: stacked {stacked:.3f} M agent-steps, "
            f"one by one in simulate ({ref['runs']} runs) {single:.3f} M"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {out}")
    return 0 if doc["pass"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
