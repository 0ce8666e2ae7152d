"""`python -m zenswarm.sim_clock`: drive the ticks of one run (lockstep or realtime).

The scenario file gives only the UAV ids to wait for and the run parameters (dt, t_max).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path

from zenswarm.access import AccessError, add_auth_arguments, auth_from_args
from zenswarm.keys import CLOCK_ID
from zenswarm.params import ParamsError
from zenswarm.scenario import ScenarioError, load_run_scenario


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m zenswarm.sim_clock", description=__doc__)
    parser.add_argument("--scenario", type=Path, required=True, help="scenario TOML file")
    parser.add_argument("--run-id", required=True, help="run id (key namespace)")
    parser.add_argument("--connect", required=True, metavar="ENDPOINT", help="router endpoint")
    parser.add_argument("--params", type=Path, help="TOML file of parameter overrides")
    parser.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    parser.add_argument("--rate", type=float, default=1.0, help="realtime: sim seconds per wall second")
    parser.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="ROLE/ID",
        help="also wait for this liveliness member before starting (e.g. recorder/recorder)",
    )
    add_auth_arguments(parser)
    parser.add_argument("--watch-parent", action="store_true", help="exit when the parent process dies")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.rate <= 0:
        print(f"clock: error: --rate must be > 0, got {args.rate}", file=sys.stderr)
        return 2
    try:
        scenario = load_run_scenario(args.scenario, args.params)
        auth = auth_from_args(args, CLOCK_ID)
    except (ScenarioError, ParamsError, AccessError) as exc:
        print(f"clock: error: {exc}", file=sys.stderr)
        return 2
    from zenswarm.messages import Roster
    from zenswarm.sim_clock.service import ClockConfig, run_clock

    p = scenario.params
    cfg = ClockConfig(
        run_id=args.run_id,
        connect=args.connect,
        uav_ids=scenario.ids,
        dt=p.dt,
        t_max=p.t_max,
        mode=args.mode,
        rate=args.rate,
        wait_for=args.wait_for,
        roster=Roster.of(scenario),
        auth=auth,
    )
    try:
        return asyncio.run(run_clock(cfg, watch_parent=args.watch_parent))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
