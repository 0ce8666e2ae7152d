"""A battery run: every scenario of a folder simulated in parallel, one table row each, a summary.

A scene passes when its minimum inter-swarm distance is at least the safe distance d0 and every
swarm arrives before `t_max` (`zenswarm battery-run` prints the table and the pass rate).

The per-scene numbers (`scene_metrics`):
* `min_inter_swarm_distance_m` (pair, time): min over time and over UAV pairs of different swarms
  (arrived, removed UAVs excluded), as in metrics.json (`analysis.separation`);
* `violating_pairs`: number of distinct inter-swarm UAV pairs that came closer than d0 (metrics.json's
  `violations` counts pair-steps instead);
* `max_path_overhead`: max over UAVs of docs/spec/model.md A4, `(L_i + |p_i(T_i) − g_i|)/|p_i(0) − g_i| − 1`;
* `min_intra_swarm_distance_m`: min over same-swarm pairs at t ≥ 20 s (acceptance A2), as in metrics.json.

`zenswarm battery-run --figure FILE` draws the rows (`analysis.plots.plot_battery`).
"""

from __future__ import annotations

import multiprocessing
import statistics
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    from zenswarm.analysis.separation import Separation
    from zenswarm.params import ParamOverrides
    from zenswarm.scenario import Scenario
    from zenswarm.trajectory import Trajectory

Row = dict[str, Any]


def scene_metrics(traj: Trajectory, d0: float, separation: Separation | None = None) -> Row:
    """The battery numbers of one run (see the module docstring); `separation`: the run's at d0, if
    the caller has it already."""
    import numpy as np

    from zenswarm.analysis.separation import trajectory_separation

    sep = trajectory_separation(traj, d0) if separation is None else separation
    pos = traj.position
    n = len(traj.ids)
    overheads = []
    for u in range(n):
        track = pos[:, u]
        track = track[~np.isnan(track[:, 0])]
        length = float(np.linalg.norm(np.diff(track, axis=0), axis=1).sum())
        direct = float(np.linalg.norm(track[0] - traj.target[u]))
        rest = float(np.linalg.norm(track[-1] - traj.target[u]))
        overheads.append((length + rest) / direct - 1.0 if direct > 0 else 0.0)
    closest = sep.inter
    arrived = all(t is not None for t in traj.arrival_time.values())
    return {
        "min_inter_swarm_distance_m": round(closest.distance, 4) if closest.pair else None,
        "min_inter_swarm_pair": list(closest.pair) if closest.pair else None,
        "min_inter_swarm_time_s": round(closest.time, 2) if closest.pair else None,
        "violating_pairs": len(sep.violating_pairs),
        "all_arrived": arrived,
        "max_path_overhead": round(max(overheads), 5),
        "t_end_s": round(float(traj.t[-1]), 2),
        "min_intra_swarm_distance_m": round(sep.intra.distance, 4) if sep.intra.pair else None,
    }


def evaluate_scene(scenario: Scenario) -> Row:
    """Simulate one scenario and return its table row (without `scene`)."""
    from zenswarm.compiled import default_path
    from zenswarm.engine import simulate

    started = time.monotonic()
    traj = simulate(scenario, path=default_path())  # a worker flies many scenes: numba's start-up pays
    return scene_row(scenario, traj, time.monotonic() - started)


def scene_row(scenario: Scenario, traj: Trajectory, wall_s: float) -> Row:
    """The table row (without `scene`) of `scenario` flown as `traj` in `wall_s` seconds."""
    row = scene_metrics(traj, scenario.params.d0)
    labels = scenario.labels
    kinds = {u.swarm: u.uav_type for u in scenario.uavs}
    d0 = scenario.params.d0
    dist = row["min_inter_swarm_distance_m"]
    row.update(
        swarms=len(labels),
        uavs=len(scenario.uavs),
        types=",".join("FW" if kinds[s] == "fixed_wing" else "Q" for s in labels),
        d0=d0,
        passed=(dist is None or dist >= d0) and row["all_arrived"],
        wall_s=round(wall_s, 2),
    )
    return row


def _worker(path: str, overrides: ParamOverrides | None) -> Row:
    from zenswarm.scenario import load_scenario

    return evaluate_scene(load_scenario(path, overrides))


def samples(scenario: Scenario) -> int:
    """A run's size for memory and balance: UAVs × recorded samples at most."""
    return len(scenario.uavs) * (scenario.params.max_steps + 1)


def run_battery(
    paths: list[Path],
    overrides: ParamOverrides | None,
    workers: int,
    worker: Callable[[str, ParamOverrides | None], Row] = _worker,
    on_done: Callable[[Row], None] | None = None,
) -> list[Row]:
    """Evaluate `paths` with `worker` in a spawn-context process pool; rows in the order of `paths`.

    A scene whose worker raised gets `error` set and `passed = False`.
    """
    rows: dict[str, Row] = {}
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures: dict[Future[Row], Path] = {pool.submit(worker, str(p), overrides): p for p in paths}
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            path = futures[fut]
            try:
                row = {"scene": path.stem, **fut.result()}
            except Exception as exc:  # noqa: BLE001 - report any crash of one scene and go on
                row = {"scene": path.stem, "error": f"{type(exc).__name__}: {exc}", "passed": False}
            rows[str(path)] = row
            if on_done is not None:
                on_done(row)
    return [rows[str(p)] for p in paths]


def summarise(rows: list[Row]) -> Row:
    """Pass rate, worst distance, median path overhead, failures by swarm count and by UAV types."""
    ok = [r for r in rows if "error" not in r]
    dists = [
        (r["min_inter_swarm_distance_m"], r["scene"])
        for r in ok
        if r["min_inter_swarm_distance_m"] is not None
    ]
    worst = min(dists) if dists else None
    by_swarms: dict[str, list[int]] = {}
    by_types: dict[str, list[int]] = {}
    for r in ok:
        kinds = set(r["types"].split(","))
        mix = "all FW" if kinds == {"FW"} else "all Q" if kinds == {"Q"} else "mixed"
        for table, key in ((by_swarms, str(r["swarms"])), (by_types, mix)):
            entry = table.setdefault(key, [0, 0])
            entry[0] += 1
            entry[1] += 0 if r["passed"] else 1
    return {
        "scenes": len(rows),
        "passed": sum(1 for r in rows if r["passed"]),
        "errors": len(rows) - len(ok),
        "pass_rate": sum(1 for r in rows if r["passed"]) / len(rows) if rows else 0.0,
        "worst_min_distance_m": worst[0] if worst else None,
        "worst_scene": worst[1] if worst else None,
        "median_min_distance_m": statistics.median(d for d, _ in dists) if dists else None,
        "median_max_path_overhead": statistics.median(r["max_path_overhead"] for r in ok) if ok else None,
        "all_arrived": sum(1 for r in ok if r["all_arrived"]),
        "scenes_below_d0": sum(1 for d, _ in dists if d < ok[0]["d0"]) if dists else 0,
        "by_swarm_count": {k: {"scenes": v[0], "failed": v[1]} for k, v in sorted(by_swarms.items())},
        "by_uav_types": {k: {"scenes": v[0], "failed": v[1]} for k, v in sorted(by_types.items())},
    }


def format_table(rows: list[Row]) -> str:
    head = (
        f"{'scene':<16} {'swarms':>6} {'uavs':>4} {'types':<17} {'min dist [m]':>12} {'pair':<12} "
        f"{'t [s]':>6} {'pairs<d0':>8} {'arrived':>7} {'overhead':>8}  result"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['scene']:<16} ERROR {r['error']}")
            continue
        d = r["min_inter_swarm_distance_m"]
        pair = "-".join(r["min_inter_swarm_pair"]) if r["min_inter_swarm_pair"] else "-"
        t = r["min_inter_swarm_time_s"]
        lines.append(
            f"{r['scene']:<16} {r['swarms']:>6} {r['uavs']:>4} {r['types']:<17} "
            f"{'-' if d is None else f'{d:.2f}':>12} {pair:<12} {'-' if t is None else f'{t:.1f}':>6} "
            f"{r['violating_pairs']:>8} {'yes' if r['all_arrived'] else 'NO':>7} "
            f"{100 * r['max_path_overhead']:>7.1f}%  {'pass' if r['passed'] else 'FAIL'}"
        )
    return "\n".join(lines)


def format_summary(s: Row, d0: float | None) -> str:
    lines = [
        f"pass rate {s['passed']}/{s['scenes']} = {100 * s['pass_rate']:.1f} %"
        + (f" (min inter-swarm distance >= d0 = {d0:g} m and all swarms arrived)" if d0 is not None else ""),
    ]
    if s["worst_min_distance_m"] is not None:
        lines.append(
            f"worst min inter-swarm distance {s['worst_min_distance_m']:.2f} m ({s['worst_scene']}); "
            f"median {s['median_min_distance_m']:.2f} m; scenes below d0: {s['scenes_below_d0']}"
        )
    if s["median_max_path_overhead"] is not None:
        lines.append(
            f"median max path overhead {100 * s['median_max_path_overhead']:.1f} %; "
            f"all swarms arrived in {s['all_arrived']} scenes"
        )
    lines.append(
        "failed by swarm count: "
        + ", ".join(f"{k}: {v['failed']}/{v['scenes']}" for k, v in s["by_swarm_count"].items())
    )
    lines.append(
        "failed by UAV types: "
        + ", ".join(f"{k}: {v['failed']}/{v['scenes']}" for k, v in s["by_uav_types"].items())
    )
    if s["errors"]:
        lines.append(f"{s['errors']} scenes crashed")
    return "\n".join(lines)
