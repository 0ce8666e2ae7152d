"""`python -m zenswarm.agents`: run one UAV process of a scenario.

The scenario file is read only for this UAV's own entry (id, swarm, type, target, initial state)
and the run parameters; everything about other UAVs comes from the bus.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path

from zenswarm.access import AccessError, add_auth_arguments, auth_from_args
from zenswarm.comm import comm_from_json
from zenswarm.keys import KeyChunkError
from zenswarm.params import ParamsError
from zenswarm.scenario import ScenarioError, load_run_scenario


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m zenswarm.agents", description=__doc__)
    parser.add_argument("--scenario", type=Path, required=True, help="scenario TOML file")
    parser.add_argument("--uav-id", required=True, help="this UAV's id in the scenario")
    parser.add_argument("--run-id", required=True, help="run id (key namespace)")
    parser.add_argument(
        "--connect", required=True, metavar="ENDPOINT", help="router endpoint, e.g. tcp/127.0.0.1:7447"
    )
    parser.add_argument("--params", type=Path, help="TOML file of parameter overrides")
    parser.add_argument(
        "--comm", type=comm_from_json, metavar="JSON", help="link conditions (default: the scenario's [comm])"
    )
    parser.add_argument("--seed", type=int, help="seed of the communication model (default: the scenario's)")
    add_auth_arguments(parser)
    parser.add_argument("--watch-parent", action="store_true", help="exit when the parent process dies")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        loaded = load_run_scenario(args.scenario, args.params)
        scenario = loaded.with_comm(args.comm or loaded.comm, loaded.seed if args.seed is None else args.seed)
        auth = auth_from_args(args, args.uav_id)
    except (ScenarioError, ParamsError, AccessError) as exc:
        print(f"uav {args.uav_id}: error: {exc}", file=sys.stderr)
        return 2
    me = next((u for u in scenario.uavs if u.id == args.uav_id), None)
    if me is None:
        print(f"uav {args.uav_id}: error: no UAV {args.uav_id!r} in {args.scenario}", file=sys.stderr)
        return 2
    from zenswarm.agents.uav import run_uav

    try:
        return asyncio.run(
            run_uav(scenario, me, args.run_id, args.connect, auth=auth, watch_parent=args.watch_parent)
        )
    except KeyChunkError as exc:
        print(f"uav {args.uav_id}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
