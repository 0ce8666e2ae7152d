"""`python -m zenswarm.analysis record ...`: the recorder service; `... report DIR`: re-render.

record: subscribes to every message of a run, appends them to DIR/states.log, publishes running
metrics, and at the clock's Stop writes metrics.json, trajectory.npz and the figures. Restarted
with the same arguments it continues DIR/states.log (the gap marked); it refuses (exit 2) a
states.log of another run or a file that is not a recording.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path

from zenswarm.access import AccessError, add_auth_arguments, auth_from_args
from zenswarm.comm import comm_from_json


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m zenswarm.analysis", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="record a run (service)")
    rec.add_argument("--scenario", type=Path, required=True, help="scenario TOML file")
    rec.add_argument("--params", type=Path, help="TOML file of parameter overrides")
    rec.add_argument(
        "--comm", type=comm_from_json, metavar="JSON", help="link conditions (default: the scenario's [comm])"
    )
    rec.add_argument("--seed", type=int, help="seed of the communication model (default: the scenario's)")
    rec.add_argument("--run-id", required=True, help="run id (key namespace)")
    rec.add_argument("--connect", required=True, metavar="ENDPOINT", help="router endpoint")
    rec.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    rec.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    rec.add_argument("--no-plots", action="store_true", help="skip the figures")
    add_auth_arguments(rec)
    rec.add_argument("--watch-parent", action="store_true", help="exit when the parent process dies")
    rep = sub.add_parser("report", help="rebuild the outputs of DIR from its recording")
    rep.add_argument("dir", type=Path, metavar="DIR")
    rep.add_argument("--no-plots", action="store_true", help="skip the figures")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "report":
        from zenswarm.analysis.recorder import print_report

        return print_report(args.dir, plots=not args.no_plots, prog="report")
    from zenswarm.params import ParamsError
    from zenswarm.scenario import ScenarioError, load_run_scenario

    try:
        loaded = load_run_scenario(args.scenario, args.params)
        scenario = loaded.with_comm(args.comm or loaded.comm, loaded.seed if args.seed is None else args.seed)
        auth = auth_from_args(args, "recorder")
    except (ScenarioError, ParamsError, AccessError) as exc:
        print(f"recorder: error: {exc}", file=sys.stderr)
        return 2
    from zenswarm.analysis.recorder import (
        LOG_FILE,
        LogRefused,
        RecorderConfig,
        header_of,
        resumable,
        run_recorder,
    )

    try:  # another run's log (or a foreign file) is bad input; the same run's is continued
        resumable(args.out / LOG_FILE, header_of(scenario, args.run_id, args.mode))
    except LogRefused as exc:
        print(f"recorder: error: {exc}", file=sys.stderr)
        return 2
    cfg = RecorderConfig(
        scenario, args.run_id, args.connect, args.out, args.mode, plots=not args.no_plots, auth=auth
    )
    try:
        return asyncio.run(run_recorder(cfg, watch_parent=args.watch_parent))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
