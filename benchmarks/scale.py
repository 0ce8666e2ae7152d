"""Lockstep at scale: ticks/s and total memory for N UAVs in a crossing airspace, spatial interest on.

For each N of `--sizes` a `zenswarm airspace` of N/`--per-swarm` swarms (50 UAVs each by default,
`--seed`) is flown by `zenswarm launch --interest spatial --per-process K --session per-process`
(K = ceil(N / 10) unless `--per-process` says; `--session per-agent` for a session per agent) for
its first `--ticks` ticks (the file's t_max cut to that); at the first size `--all-to-all-at`
(default 100) it is also flown with `--interest all`, for the ratio. Per run it prints and records:

* `ticks_per_s`: the clock's rate, Start to Stop; `window_ticks_per_s` over each 100 ticks (from the
  launch's progress lines) and the slowest of them;
* `rss_mb_total`: the largest sum, over the samples taken every 2 s, of the RSS of every process
  of the launch (pids.json: launcher, router, recorder, clock, UAV processes), and per UAV;
* `cpu_s`: CPU seconds used by the router, the clock, the recorder, the UAV processes and the
  launcher (from /proc, the last sample before they exit);
* `msgs_per_uav_tick`: the peer states a UAV took in per tick (its log's "peer states heard"),
  the mean over the UAVs, and `cell_changes` / `declare_ms`: re-subscriptions per UAV and the
  time they cost;
* `violations`, `min_inter_swarm_m` from metrics.json (over the ticks flown), and
  `close_other_swarm_pairs`: pairs of UAVs of different swarms within `CLOSE_M` of each other at
  the last tick (whether the swarms met: 0 while they are still apart);
* `load`: `uptime`'s load averages before and after.

Writes benchmarks/results/scale.json. Not a test; heavy at 1000 UAVs (run it with `nice`).

    python -m benchmarks.scale [--sizes 100 300 1000] [--ticks 200] [--per-process auto] [--seed 1]
    python -m benchmarks.scale --sizes 1000 --ticks 1200 --start-distance 900 1400 --all-to-all-at 0
    python -m benchmarks.scale --cells --sizes 300 --ticks 600    # cell size and margin, no launch
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from benchmarks.lockstep import clock_rate, env, rss_mb  # noqa: E402

SAMPLE_S = 2.0
CLOSE_M = 100.0
TICK_S = os.sysconf("SC_CLK_TCK")


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of `pid` and its threads so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK_S


def airspace(
    path: Path, n: int, per_swarm: int, seed: int, ticks: int, start: tuple[float, float] | None = None
) -> None:
    from zenswarm.airspace import AirspaceConfig, generate_airspace

    swarms = max(1, n // per_swarm)
    cfg = AirspaceConfig(swarms=swarms, per_swarm=n // swarms)
    if start is not None:
        cfg = dataclasses.replace(cfg, start_distance_m=start)
    text = generate_airspace(seed, cfg)
    text = re.sub(r"(?m)^t_max = .*$", f"t_max = {ticks * 0.1:.1f}", text)
    path.write_text(text)


def run(scn: Path, out: Path, interest: str, per_process: int, session: str) -> dict[str, object]:
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scn), "--out", str(out), "--no-plots"]
    cmd += ["--interest", interest, "--per-process", str(per_process), "--session", session]
    before = load()
    started = time.monotonic()
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rss_total = 0.0
    cpu: dict[str, float] = {}
    pids_file = out / "pids.json"
    while proc.poll() is None:
        time.sleep(SAMPLE_S)
        try:
            pids: dict[str, int] = json.loads(pids_file.read_text())
        except (OSError, ValueError):
            continue
        rss = [r for r in (rss_mb(p) for p in pids.values()) if r is not None]
        rss_total = max(rss_total, sum(rss))
        for name, pid in pids.items():
            used = cpu_s(pid)
            if used is not None:
                cpu[name] = used
    stdout, stderr = proc.communicate()
    wall = time.monotonic() - started
    if proc.returncode != 0:
        kept = Path(tempfile.gettempdir()) / f"scale-failed-{out.name}"
        shutil.rmtree(kept, ignore_errors=True)
        shutil.copytree(out / "logs", kept)
        raise SystemExit(f"launch of {scn.name} ({interest}) failed (logs in {kept}):\n{stderr[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    heard, ticks, changes, declare = [], [], [], []
    for log in (out / "logs").glob("uav*.log"):
        for m in re.finditer(
            r"at tick (\d+) after .*? peer states heard (\d+)"
            r"(?:, cell subscriptions changed (\d+) times \((\d+\.\d+) ms\))?",
            log.read_text(),
        ):
            ticks.append(int(m.group(1)))
            heard.append(int(m.group(2)))
            if m.group(3) is not None:
                changes.append(int(m.group(3)))
                declare.append(float(m.group(4)))
    n = metrics["n_uavs"]
    roles = {"router": 0.0, "clock": 0.0, "recorder": 0.0, "uavs": 0.0}
    for name, used in cpu.items():
        roles["uavs" if name.startswith("uav") else name] = roles.get(name, 0.0) + used
    return {
        "interest": interest,
        "session": session,
        "n": n,
        "processes": -(-n // per_process),
        "ticks": metrics["steps"],
        "ticks_per_s": clock_rate(out / "logs" / "clock.log"),
        "slowest_window_ticks_per_s": min(window_rates(stderr), default=None),
        "window_ticks_per_s": window_rates(stderr),
        "wall_s": round(wall, 1),
        "rss_mb_total": round(rss_total, 1),
        "rss_mb_per_uav": round(rss_total / n, 2),
        "cpu_s": {k: round(v, 1) for k, v in roles.items()},
        "msgs_per_uav_tick": round(sum(heard) / max(1, sum(ticks)), 2),
        "uavs_reporting": len(heard),
        "cell_changes_per_uav": round(statistics.mean(changes), 2) if changes else None,
        "declare_ms_per_uav": round(statistics.mean(declare), 2) if declare else None,
        "violations": metrics["violations"],
        "min_inter_swarm_m": metrics["min_inter_swarm_distance_m"],
        "close_other_swarm_pairs": close_pairs(out / "trajectory.npz"),
        "load_before": before,
        "load_after": load(),
        "launch_line": stdout.strip().splitlines()[-2] if stdout.strip() else "",
    }


WINDOW_TICKS = 100
"""`slowest_window_ticks_per_s`: the rate over each run of this many ticks."""


def window_rates(progress: str, window: int = WINDOW_TICKS) -> list[float]:
    """Ticks per second over each `window` ticks, from the launch's progress lines
    ("launch: k/K ticks (p %), t s, ..."), interpolated between them; [] if too few."""
    points = [
        (int(m[1]), float(m[2]))
        for m in re.finditer(r"launch: (\d+)/\d+ ticks \(\d+ %\), ([\d.]+) s", progress)
    ]
    if len(points) < 2:
        return []

    def wall_at(k: float) -> float:
        for (k0, t0), (k1, t1) in itertools.pairwise(points):
            if k0 <= k <= k1:
                return t0 + (t1 - t0) * (k - k0) / max(1, k1 - k0)
        raise ValueError(k)

    first, last = points[0][0], points[-1][0]
    edges = [first, *range((first // window + 1) * window, last, window), last]
    return [
        round((b - a) / (wall_at(b) - wall_at(a)), 2)
        for a, b in itertools.pairwise(edges)
        if b - a >= window / 2 and wall_at(b) > wall_at(a)
    ]


def close_pairs(trajectory: Path) -> int:
    """Pairs of UAVs of different swarms within `CLOSE_M` at the last tick with a state."""
    from scipy.spatial import cKDTree

    from zenswarm.analysis.outputs import read_trajectory

    traj = read_trajectory(trajectory)
    present = np.flatnonzero(np.isfinite(traj.position[:, :, 0]).any(axis=1))
    if not len(present):
        return 0
    pos = traj.position[present[-1]]
    idx = np.flatnonzero(np.isfinite(pos[:, 0]))
    pairs = cKDTree(pos[idx]).query_pairs(CLOSE_M, output_type="ndarray")
    swarm = np.asarray(traj.swarm)[idx]
    return int(np.count_nonzero(swarm[pairs[:, 0]] != swarm[pairs[:, 1]])) if len(pairs) else 0


def cells_table(
    n: int, per_swarm: int, seed: int, ticks: int, sizes: list[float], margins: list[float], start: int = 0
) -> list[dict[str, object]]:
    """Cell size and margin against the range, on the airspace's straight-line flight (no model, no
    bus) from tick `start`: per UAV and tick, the cells subscribed, the peer states those cells
    hold (what it takes in) against those within range (what it needs), and re-subscriptions per
    UAV per 100 s."""
    from zenswarm.airspace import AirspaceConfig, airspace_scenario
    from zenswarm.cells import Interest, cell_of

    swarms = max(1, n // per_swarm)
    s = airspace_scenario(seed, AirspaceConfig(swarms=swarms, per_swarm=n // swarms))
    r = s.comm.range
    assert r is not None
    p0 = np.array([u.position for u in s.uavs])
    v = np.array([u.velocity for u in s.uavs])
    out: list[dict[str, object]] = []
    for size in sizes:
        for margin in margins:
            interests = [Interest(range=r, step=7.5 * 0.1, margin=margin, size=size) for _ in s.uavs]
            subscribed = taken = needed = 0
            for k in range(start, start + ticks):
                pos = p0 + v * (k * 0.1)
                count: dict[str, int] = {}
                for x, y in pos[:, :2].tolist():
                    c = cell_of(x, y, size)
                    count[c] = count.get(c, 0) + 1
                d2 = ((pos[:, None, :2] - pos[None, :, :2]) ** 2).sum(axis=2)
                needed += int((d2 <= r * r).sum()) - len(pos)
                for it, (x, y) in zip(interests, pos[:, :2].tolist(), strict=True):
                    it.update(x, y)
                    subscribed += len(it.cells)
                    taken += sum(count.get(c, 0) for c in it.cells) - 1
            uav_ticks = ticks * len(s.uavs)
            out.append(
                {
                    "n": len(s.uavs),
                    "from_tick": start,
                    "range_m": r,
                    "cell_m": size,
                    "margin_m": margin,
                    "cells_per_uav": round(subscribed / uav_ticks, 1),
                    "states_taken_per_uav_tick": round(taken / uav_ticks, 1),
                    "states_in_range_per_uav_tick": round(needed / uav_ticks, 1),
                    "resubscriptions_per_uav_per_100s": round(
                        sum(it.changes - 1 for it in interests) / len(interests) / (ticks * 0.1) * 100, 2
                    ),
                }
            )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000])
    parser.add_argument("--ticks", type=int, default=200, help="ticks flown per run (default 200)")
    parser.add_argument("--per-swarm", type=int, default=50, help="UAVs per swarm (default 50)")
    parser.add_argument(
        "--per-process",
        default="auto",
        help="UAV agents per process; auto (default): ceil(N / 10), about ten processes at every N",
    )
    parser.add_argument(
        "--session",
        choices=["per-process", "per-agent"],
        default="per-process",
        help="per-process (default): the agents of a process share its session and receive path"
        " (`launch --session per-process`); per-agent: a session each",
    )
    parser.add_argument("--seed", type=int, default=1, help="airspace seed (default 1)")
    parser.add_argument(
        "--start-distance",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="the swarms' start distance from the centre [m] (default: `zenswarm airspace`'s,"
        " 1500 2200; 900 1400 makes them meet from tick ≈ 600, a crossing in 1200 ticks)",
    )
    parser.add_argument("--all-to-all-at", type=int, default=100, help="also fly this size all-to-all")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "scale.json")
    parser.add_argument(
        "--cells",
        action="store_true",
        help="instead: cell size (range/2, range, 2·range) and margin (5, 20, 50 m) on straight-line"
        " flight of the first size's airspace, no launch",
    )
    parser.add_argument(
        "--from-tick", type=int, default=2500, help="--cells: first tick (default 2500: the swarms meet)"
    )
    args = parser.parse_args()
    if args.cells:
        sizes, margins = [100.0, 200.0, 400.0], [5.0, 20.0, 50.0]
        table = cells_table(
            args.sizes[0], args.per_swarm, args.seed, args.ticks, sizes, margins, args.from_tick
        )
        for row in table:
            r = row
            print(
                f"N={r['n']} range {r['range_m']:g} m cell {r['cell_m']:g} m margin {r['margin_m']:g} m:"
                f" {r['cells_per_uav']} cells/UAV, states taken {r['states_taken_per_uav_tick']}"
                f" vs in range {r['states_in_range_per_uav_tick']} per UAV-tick,"
                f" {r['resubscriptions_per_uav_per_100s']} re-subscriptions per UAV per 100 s",
                flush=True,
            )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"cells": table}, indent=1) + "\n")
        return 0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            scn = Path(tmp) / f"airspace-{n}.toml"
            airspace(scn, n, args.per_swarm, args.seed, args.ticks, args.start_distance)
            for interest in ["spatial", *(["all"] if n == args.all_to_all_at else [])]:
                k = -(-n // 10) if args.per_process == "auto" else int(args.per_process)
                row = run(scn, Path(tmp) / f"run-{n}-{interest}", interest, k, args.session)
                rows.append(row)
                cpu = row["cpu_s"]
                print(
                    f"N={n:5d} {interest:7s} {args.session} {row['processes']:3d} proc  "
                    f"{row['ticks_per_s']:6.2f} ticks/s (slowest {WINDOW_TICKS} ticks: "
                    f"{row['slowest_window_ticks_per_s']})  "
                    f"RSS {row['rss_mb_total']:8.0f} MB ({row['rss_mb_per_uav']:.1f}/UAV)  "
                    f"{row['msgs_per_uav_tick']:6.1f} msgs/UAV/tick  violations {row['violations']}  "
                    f"other-swarm pairs < {CLOSE_M:.0f} m at the end {row['close_other_swarm_pairs']}  "
                    f"cpu s router/clock/recorder/uavs {cpu['router']}/{cpu['clock']}/{cpu['recorder']}/"  # type: ignore[index]
                    f"{cpu['uavs']}  load {row['load_before']} -> {row['load_after']}",  # type: ignore[index]
                    flush=True,
                )
    spatial = {r["n"]: r for r in rows if r["interest"] == "spatial"}
    full = [r for r in rows if r["interest"] == "all"]
    if full and full[0]["n"] in spatial:
        ratio = float(spatial[full[0]["n"]]["ticks_per_s"]) / float(full[0]["ticks_per_s"])  # type: ignore[arg-type]
        print(f"spatial / all-to-all at N={full[0]['n']}: {ratio:.2f}× the tick rate")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"cpus": os.cpu_count(), "args": vars(args) | {"out": str(args.out)}, "rows": rows}, indent=1
        )
        + "\n"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
