"""What authentication costs: lockstep `zenswarm launch` runs with --insecure, with the default
(usrpwd + the router's ACL) and over mutual TLS, interleaved.

    .venv/bin/python -m benchmarks.auth [--scenario F] [--t-max S] [--reps N] [--out FILE]

Prints the median lockstep ticks/s (the launcher's own figure, from Start to Stop) and the wall
time of each launch (start-up included: the router, N+2 sessions authenticating) per mode, and
writes every figure and the load average to JSON (default benchmarks/results/auth.json).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODES = ("insecure", "auth", "tls")


def launch(scenario: Path, folder: Path, mode: str, certs: Path) -> tuple[float, float]:
    """(ticks/s, wall seconds) of one lockstep launch in `mode`."""
    extra = {"insecure": ["--insecure"], "auth": [], "tls": ["--tls", str(certs)]}[mode]
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scenario), "--out", str(folder)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    start = time.monotonic()
    done = subprocess.run([*cmd, "--no-plots", *extra], capture_output=True, text=True, env=env, check=False)
    wall = time.monotonic() - start
    m = re.search(r"([0-9.]+) ticks/s", done.stdout)
    if done.returncode != 0 or m is None:
        raise SystemExit(f"launch ({mode}) failed: {done.stderr.strip().splitlines()[-1:]}")
    return float(m.group(1)), wall


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.auth", description=__doc__)
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper-4.toml")
    ap.add_argument("--t-max", type=float, default=40.0, help="sim seconds per run (default 40)")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "auth.json")
    args = ap.parse_args()
    load_before = os.getloadavg()
    figures: dict[str, dict[str, list[float]]] = {m: {"ticks_per_s": [], "wall_s": []} for m in MODES}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        text = re.sub(r"(?m)^t_max = .*$", f"t_max = {args.t_max!r}", args.scenario.read_text())
        scenario = folder / args.scenario.name
        scenario.write_text(text)
        certs = folder / "certs"
        subprocess.run(
            [sys.executable, "-m", "zenswarm.cli", "certs", str(certs), "--scenario", str(scenario)],
            check=True,
            capture_output=True,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
        for rep in range(args.reps):
            for mode in MODES:
                rate, wall = launch(scenario, folder / f"{mode}-{rep}", mode, certs)
                figures[mode]["ticks_per_s"].append(rate)
                figures[mode]["wall_s"].append(wall)
    print(f"{args.scenario.name}, t_max {args.t_max} s, {args.reps} interleaved repetitions")
    print(f"{'mode':<10}{'ticks/s (median)':>18}{'wall s (median)':>18}")
    base = statistics.median(figures["insecure"]["ticks_per_s"])
    for mode in MODES:
        rate = statistics.median(figures[mode]["ticks_per_s"])
        wall = statistics.median(figures[mode]["wall_s"])
        print(f"{mode:<10}{rate:>18.0f}{wall:>18.1f}   ({rate / base:.2f} of insecure)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "scenario": args.scenario.name,
        "t_max_s": args.t_max,
        "reps": args.reps,
        "figures": figures,
        "load_before": load_before,
        "load_after": os.getloadavg(),
    }
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
