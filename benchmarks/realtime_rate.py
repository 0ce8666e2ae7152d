"""The fastest realtime rate this machine sustains for a scenario, by a short search of short runs.

Each try is `zenswarm launch SCENARIO --mode realtime --rate R` of a copy of the scenario cut to
`--t-max` sim seconds; a rate is sustained when the run is not `overloaded` (metrics.json
`realtime`: achieved >= 90 % of R, <= 5 % of decisions stale, <= 5 % of UAV-ticks coasted; see
docs/architecture.md, "Clock modes"). The search doubles R from `--start` until a run is
overloaded (or `--max-rate`), then bisects (geometrically) between the last sustained and the
first overloaded rate `--steps` times. Prints every try and the largest sustained rate; exit 0, or
1 if even `--start` was overloaded. The answer is the machine's *now*: on a shared host it moves
with the other load, so repeat it (`--repeat`) and keep a margin below it. Not a test.

    python -m benchmarks.realtime_rate scenarios/paper-4.toml [--t-max 60] [--start 2] [--steps 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def cut_scenario(source: Path, t_max: float, folder: Path) -> Path:
    """A copy of `source` whose run lasts `t_max` sim seconds."""
    text = source.read_text()
    line = f"t_max = {t_max!r}"
    text, n = re.subn(r"(?m)^t_max\s*=.*$", line, text, count=1)
    if n == 0:  # no t_max (the default): add one before the first table
        head, sep, tail = text.partition("\n[")
        text = f"{head}\n{line}\n{sep}{tail}" if sep else f"{text}\n{line}\n"
    path = folder / source.name
    path.write_text(text)
    return path


def try_rate(scenario: Path, rate: float, out: Path) -> dict[str, Any]:
    """One realtime launch at `rate`; its metrics' `realtime` section (plus `exit`, `wall_s`)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scenario), "--mode", "realtime"]
    cmd += ["--rate", f"{rate:g}", "--out", str(out), "--no-plots"]
    started = time.monotonic()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.monotonic() - started
    if done.returncode != 0:
        return {
            "rate": rate,
            "exit": done.returncode,
            "overloaded": True,
            "wall_s": wall,
            "error": done.stderr.strip().splitlines()[-1:] or [""],
        }
    rt: dict[str, Any] = json.loads((out / "metrics.json").read_text())["realtime"]
    return {"rate": rate, "exit": 0, "wall_s": wall, **rt}


def describe(r: dict[str, Any]) -> str:
    if r["exit"] != 0:
        return f"rate {r['rate']:8.3g}: launch failed (exit {r['exit']}): {r['error'][0]}"

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:5.1f} %"

    verdict = "OVERLOADED" if r["overloaded"] else "sustained"
    return (
        f"rate {r['rate']:8.3g}: achieved {r['achieved_rate']:7.3g} (worst {r['window_s']:g} s "
        f"{r['worst_window_rate']:7.3g}), stale decisions {pct(r['stale_decision_share'])}, "
        f"coasted {pct(r['coasted_share'])}, age p95 {r['stale_state_age_ticks']['p95']} ticks: {verdict}"
    )


def search(
    scenario: Path, *, t_max: float, start: float, max_rate: float, steps: int
) -> list[dict[str, Any]]:
    tries: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="zenswarm-rate-") as tmp:
        cut = cut_scenario(scenario, t_max, Path(tmp))

        def run(rate: float) -> bool:
            r = try_rate(cut, rate, Path(tmp) / f"r{len(tries)}")
            tries.append(r)
            print(describe(r), flush=True)
            return not r["overloaded"]

        good, bad = 0.0, math.inf
        rate = start
        while rate <= max_rate:
            if run(rate):
                good, rate = rate, rate * 2
            else:
                bad = rate
                break
        if good == 0.0 or bad == math.inf:
            return tries
        for _ in range(steps):
            mid = math.sqrt(good * bad)
            if run(mid):
                good = mid
            else:
                bad = mid
    return tries


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--t-max", type=float, default=60.0, help="sim seconds per try (default 60)")
    ap.add_argument("--start", type=float, default=2.0, help="first rate tried (default 2)")
    ap.add_argument("--max-rate", type=float, default=1024.0, help="stop doubling here (default 1024)")
    ap.add_argument("--steps", type=int, default=3, help="bisection steps (default 3)")
    ap.add_argument("--repeat", type=int, default=1, help="whole searches; reports each and the lowest")
    ap.add_argument("--json", type=Path, help="also write every try to this file")
    args = ap.parse_args(argv)
    found: list[float] = []
    all_tries: list[dict[str, Any]] = []
    for n in range(args.repeat):
        if args.repeat > 1:
            print(f"search {n + 1} of {args.repeat}:")
        tries = search(
            args.scenario, t_max=args.t_max, start=args.start, max_rate=args.max_rate, steps=args.steps
        )
        all_tries += tries
        ok = [r["rate"] for r in tries if not r["overloaded"]]
        if not ok:
            print(f"even rate {args.start:g} is overloaded on this machine now")
            return 1
        found.append(max(ok))
        bad = [r["rate"] for r in tries if r["overloaded"]]
        above = f"; first overloaded {min(bad):.3g}" if bad else f" (not overloaded up to {args.max_rate:g})"
        print(f"{args.scenario.name}: sustained rate {max(ok):.3g}{above}")
    if args.repeat > 1:
        print(f"{args.scenario.name}: sustained rate over {args.repeat} searches: lowest {min(found):.3g}")
    if args.json:
        args.json.write_text(
            json.dumps(
                {"scenario": str(args.scenario), "t_max": args.t_max, "sustained": found, "tries": all_tries},
                indent=1,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
