"""Soak: a long realtime launch of many UAV processes; does any process grow, is any state lost?

Launches `zenswarm launch --mode realtime --rate R` of a generated scene (`--uavs` N fixed-wing
UAVs in swarms of 10 on lanes 3 km apart, flying +x towards targets 20 km away, so no swarm
arrives within `--duration` sim seconds), samples the resident set size (VmRSS) of every process
of the run (launcher, router, recorder, clock, each UAV) every `--sample-every` wall seconds while
the clock runs, and at the end counts lost states: a UAV sends one state at Start and one per
decision (its final `UavStats`, in the recording), the recording holds those that reached the
recorder. Growth per process is its RSS at the last sample against its RSS at the end of the
warm-up (`--warmup` wall seconds after Start). Prints a table and writes JSON; exit 0 only if every
process grew by less than `GROWTH_TARGET` and no state was lost. Not a test.

    python -m benchmarks.soak [--uavs 50] [--duration 1800] [--rate 1] [--out benchmarks/results/soak.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))
from benchmarks.lockstep import rss_mb  # noqa: E402 (after the path above)

GROWTH_TARGET = 0.10
"""Largest accepted RSS growth of a process after warm-up (fraction of its warmed-up RSS)."""


def lanes_toml(n: int, t_max: float) -> str:
    """`n` fixed-wing UAVs in swarms of 10 on lanes 3 km apart, flying +x to x = 20 km."""
    lines = [f'name = "soak-{n}"', "dt = 0.1", f"t_max = {t_max!r}", ""]
    for s in range((n + 9) // 10):
        y = 3000.0 * s
        lines += ["[[swarm]]", f'label = "S{s}"', 'uav_type = "fixed_wing"', f"target = [20000.0, {y}, 0.0]"]
        for m in range(min(10, n - 10 * s)):
            pos = f"[{30.0 * (m % 5)}, {y + 30.0 * (m // 5)}, 0.0]"
            lines += [
                "[[swarm.uav]]",
                f'id = "uav{10 * s + m + 1}"',
                f"position = {pos}",
                "velocity = [5.0, 0.0, 0.0]",
            ]
    return "\n".join(lines) + "\n"


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def pids_of(out: Path) -> dict[str, int]:
    try:
        pids: dict[str, int] = json.loads((out / "pids.json").read_text())
    except (OSError, ValueError):
        return {}
    return pids


def soak(
    n: int, duration: float, rate: float, sample_every: float, warmup: float, out: Path
) -> dict[str, Any]:
    scn = out / f"soak-{n}.toml"
    scn.write_text(lanes_toml(n, duration))
    run = out / "run"
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scn), "--out", str(run), "--no-plots"]
    cmd += ["--mode", "realtime", "--rate", str(rate)]
    log = (out / "launch.log").open("w")
    proc = subprocess.Popen(cmd, env=env(), stdout=log, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    while proc.poll() is None and len(pids_of(run)) < n + 4:  # launcher, router, recorder, clock, UAVs
        time.sleep(0.2)
    pids = pids_of(run)
    samples: list[tuple[float, dict[str, float]]] = []  # (wall s since the launch, {name: RSS MB})
    load = [os.getloadavg()[0]]
    while proc.poll() is None:
        if rss_mb(pids.get("clock", -1)) is None:  # the clock has stopped: the run is over
            break
        rss = {name: r for name, pid in pids.items() if (r := rss_mb(pid)) is not None}
        samples.append((time.monotonic() - t0, rss))
        load.append(os.getloadavg()[0])
        time.sleep(sample_every)
    code = proc.wait()
    log.close()
    wall = time.monotonic() - t0
    return {"exit": code, "wall_s": wall, "samples": samples, "load": load, "run": run, "pids": pids} | {
        "n": n,
        "duration": duration,
        "rate": rate,
        "warmup": warmup,
    }


def states_count(run: Path) -> dict[str, Any]:
    """States each UAV sent (1 + its decisions, from its final stats) and the recording holds."""
    from zenswarm.analysis.recorder import read_log
    from zenswarm.messages import UavState, UavStats

    log = read_log(run / "states.log")
    recorded: Counter[str] = Counter()
    last: dict[str, UavStats] = {}
    for m in log.messages:
        if isinstance(m, UavState):
            recorded[m.sender] += 1
        elif isinstance(m, UavStats):
            last[m.sender] = m
    sent = {u: s.decisions + 1 for u, s in last.items()}
    finals = sum(s.final for s in last.values())
    lost = {u: sent[u] - recorded[u] for u in sent if sent[u] != recorded[u]}
    return {
        "sent": sum(sent.values()),
        "recorded": sum(recorded[u] for u in sent),
        "lost": sum(lost.values()),
        "lost_by_uav": lost,
        "uavs_with_final_stats": finals,
    }


def growth(samples: list[tuple[float, dict[str, float]]], start_s: float) -> dict[str, dict[str, float]]:
    """Per process: RSS [MB] at the first sample after `start_s` and at the last sample, and the growth."""
    later = [(t, r) for t, r in samples if t >= start_s] or samples[-1:]
    first, last = later[0][1], samples[-1][1]
    out = {}
    for name in sorted(first):
        if name in last:
            out[name] = {
                "warm_mb": first[name],
                "end_mb": last[name],
                "growth": last[name] / first[name] - 1.0,
            }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--uavs", type=int, default=50, help="UAV processes (default 50)")
    ap.add_argument("--duration", type=float, default=1800.0, help="sim seconds (default 1800: 30 min)")
    ap.add_argument("--rate", type=float, default=1.0, help="realtime rate, sim s per wall s (default 1)")
    ap.add_argument("--sample-every", type=float, default=10.0, help="wall seconds between RSS samples")
    ap.add_argument(
        "--warmup",
        type=float,
        help="wall seconds after Start before the reference RSS (default: 1/10 of the run)",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "soak.json")
    ap.add_argument("--keep", type=Path, help="keep the run folder here (default: a temporary one)")
    args = ap.parse_args()
    wall_run = args.duration / args.rate
    warmup = args.warmup if args.warmup is not None else max(wall_run / 10, 2 * args.sample_every)
    with tempfile.TemporaryDirectory(prefix="zenswarm-soak-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        r = soak(args.uavs, args.duration, args.rate, args.sample_every, warmup, folder)
        run: Path = r["run"]
        metrics = json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").is_file() else {}
        counts = states_count(run) if (run / "states.log").is_file() else {}
    samples = r["samples"]
    if not samples:
        print(f"soak: the launch exited ({r['exit']}) before any sample", file=sys.stderr)
        return 1
    # the clock joins after the UAVs: warm-up counts from the first sample that has every process
    start = next((t for t, s in samples if len(s) == len(r["pids"])), samples[0][0])
    per = growth(samples, start + warmup)
    roles = {
        "launcher": ["launcher"],
        "router": ["router"],
        "recorder": ["recorder"],
        "clock": ["clock"],
        "uav": [p for p in per if p.startswith("uav-")],
    }
    rt = metrics.get("realtime", {})
    print(
        f"soak: {args.uavs} UAVs, {args.duration:g} sim s at rate {args.rate:g} ({r['wall_s']:.0f} s wall, "
        f"exit {r['exit']}), {len(samples)} RSS samples every {args.sample_every:g} s, "
        f"warm-up {warmup:.0f} s; "
        f"load {min(r['load']):.1f}-{max(r['load']):.1f}"
    )
    print(f"{'process':<10} {'warm MB':>9} {'end MB':>9} {'growth':>8}  (UAVs: median / max growth)")
    table = {}
    for role, names in roles.items():
        rows = [per[n] for n in names if n in per]
        if not rows:
            continue
        worst = max(rows, key=lambda x: x["growth"])
        med = statistics.median(x["growth"] for x in rows)
        table[role] = {
            "n": len(rows),
            "warm_mb": worst["warm_mb"],
            "end_mb": worst["end_mb"],
            "max_growth": worst["growth"],
            "median_growth": med,
        }
        extra = f"  median {100 * med:+.1f} %" if len(rows) > 1 else ""
        print(
            f"{role:<10} {worst['warm_mb']:9.1f} {worst['end_mb']:9.1f}"
            f" {100 * worst['growth']:+7.1f} %{extra}"
        )
    print(
        f"states sent {counts.get('sent')}, recorded {counts.get('recorded')}, lost {counts.get('lost')}; "
        f"achieved rate {rt.get('achieved_rate')}, stale decisions {rt.get('stale_decision_share')}, "
        f"coasted {rt.get('coasted_share')}, overloaded {rt.get('overloaded')}"
    )
    ok = (
        r["exit"] == 0
        and bool(counts)
        and counts["lost"] == 0
        and all(v["max_growth"] < GROWTH_TARGET for v in table.values())
    )
    result = {
        "uavs": args.uavs,
        "duration_sim_s": args.duration,
        "rate": args.rate,
        "exit": r["exit"],
        "wall_s": r["wall_s"],
        "warmup_s": warmup,
        "sample_every_s": args.sample_every,
        "load": {"min": min(r["load"]), "max": max(r["load"])},
        "growth_target": GROWTH_TARGET,
        "by_role": table,
        "per_process": per,
        "states": counts,
        "realtime": {
            k: rt.get(k)
            for k in (
                "achieved_rate",
                "worst_window_rate",
                "stale_decision_share",
                "coasted_share",
                "missed_ticks",
                "ticks",
                "overloaded",
            )
        },
        "rss_series": {
            "t_s": [t for t, _ in samples],
            "mb": {n: [s.get(n) for _, s in samples] for n in sorted(per)},
        },
        "targets_met": ok,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(
        f"targets (< {GROWTH_TARGET:.0%} RSS growth per process, 0 lost): {'met' if ok else 'NOT met'};"
        f" wrote {args.out}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
