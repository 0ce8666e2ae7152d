"""`python -m zenswarm.agents`: run one UAV process of a scenario, or several UAVs in one process.

The scenario file is read only for this UAV's own entry (id, swarm, type, target, initial state)
and the run parameters; everything about other UAVs comes from the bus. `--uav-id a,b,c` hosts
several UAVs in one process: each is its own asyncio agent with its own Zenoh session, user and
liveliness token, and learns of the others only from the bus (`--credentials F1,F2,…`: one file
per id, in order); with `--session per-process` they share one session instead, opened with the
first id's credentials (`--credentials F`). `--interest spatial` subscribes each UAV to the
airspace cells within its communication range only (`zenswarm.cells`).
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import sys
from collections.abc import Sequence
from pathlib import Path

from zenswarm.access import AccessError, add_auth_arguments, auth_from_args
from zenswarm.cells import interest_for
from zenswarm.comm import comm_from_json
from zenswarm.keys import KeyChunkError
from zenswarm.lifecycle import raise_open_files_limit
from zenswarm.messages import Roster
from zenswarm.params import ParamsError
from zenswarm.scenario import ScenarioError, load_run_scenario

GC_THRESHOLD = 20_000
"""Allocations between young-generation collections in a UAV process (Python's default: 700)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m zenswarm.agents", description=__doc__)
    parser.add_argument("--scenario", type=Path, required=True, help="scenario TOML file")
    parser.add_argument(
        "--uav-id", required=True, help="this UAV's id in the scenario (a,b,c: several UAVs in this process)"
    )
    parser.add_argument("--run-id", required=True, help="run id (key namespace)")
    parser.add_argument(
        "--connect", required=True, metavar="ENDPOINT", help="router endpoint, e.g. tcp/127.0.0.1:7447"
    )
    parser.add_argument("--params", type=Path, help="TOML file of parameter overrides")
    parser.add_argument(
        "--comm", type=comm_from_json, metavar="JSON", help="link conditions (default: the scenario's [comm])"
    )
    parser.add_argument("--seed", type=int, help="seed of the communication model (default: the scenario's)")
    parser.add_argument(
        "--interest",
        choices=["all", "spatial"],
        default="all",
        help="all: hear every UAV; spatial: only the cells within the communication range (needs one)",
    )
    parser.add_argument(
        "--cell-size", type=float, metavar="M", help="spatial: cell side (default: the range)"
    )
    parser.add_argument(
        "--cell-margin", type=float, metavar="M", help="spatial: re-subscription margin (default: range / 10)"
    )
    parser.add_argument(
        "--session",
        choices=["per-agent", "per-process"],
        default="per-agent",
        help="per-agent (default): each UAV its own zenoh session; per-process: the UAVs of this"
        " process share one (the first id's user) and its receive path, each with its own publishers",
    )
    add_auth_arguments(parser)
    parser.add_argument("--watch-parent", action="store_true", help="exit when the parent process dies")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    ids = args.uav_id.split(",")
    raise_open_files_limit()  # a session per agent
    name = f"uav {args.uav_id}" if len(ids) == 1 else f"uavs {ids[0]}..{ids[-1]}"
    try:
        loaded = load_run_scenario(args.scenario, args.params)
        scenario = loaded.with_comm(args.comm or loaded.comm, loaded.seed if args.seed is None else args.seed)
        if args.session == "per-process":  # (one session, as the first UAV's user)
            auths = [auth_from_args(args, ids[0])] * len(ids)
        else:
            auths = [auth_from_args(a, u) for a, u in zip(_own_credentials(args, len(ids)), ids, strict=True)]
        if args.interest == "spatial":
            roster = Roster.of(scenario)
            interest_args = (scenario.comm.range, roster.v_bound, roster.dt, args.cell_size, args.cell_margin)
            interest_for(*interest_args)  # (validates)
    except (ScenarioError, ParamsError, AccessError) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{name}: error: --interest spatial: {exc}", file=sys.stderr)
        return 2
    by_id = {u.id: u for u in scenario.uavs}
    for uav_id in ids:
        if uav_id not in by_id:
            print(f"{name}: error: no UAV {uav_id!r} in {args.scenario}", file=sys.stderr)
            return 2
    if len(set(ids)) != len(ids):
        print(f"{name}: error: --uav-id names a UAV twice", file=sys.stderr)
        return 2
    from zenswarm.agents.uav import run_uav, run_uavs

    # an agent allocates many short-lived containers and makes next to no cycles: collect rarely,
    # and never again through what start-up built (modules, compiled kernels)
    gc.freeze()
    gc.set_threshold(GC_THRESHOLD, 20, 100)
    try:
        if len(ids) == 1:
            interest = None if args.interest == "all" else interest_for(*interest_args)
            return asyncio.run(
                run_uav(
                    scenario,
                    by_id[ids[0]],
                    args.run_id,
                    args.connect,
                    auth=auths[0],
                    watch_parent=args.watch_parent,
                    interest=interest,
                )
            )
        interests = [None if args.interest == "all" else interest_for(*interest_args) for _ in ids]
        return asyncio.run(
            run_uavs(
                scenario,
                [by_id[u] for u in ids],
                args.run_id,
                args.connect,
                auths=auths,
                watch_parent=args.watch_parent,
                interests=interests,
                shared_session=args.session == "per-process",
            )
        )
    except KeyChunkError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def _own_credentials(args: argparse.Namespace, n: int) -> list[argparse.Namespace]:
    """The flags of each UAV of this process: `--credentials F1,F2,…` gives one file per id."""
    if n == 1 or args.credentials is None:
        return [args] * n
    files = str(args.credentials).split(",")
    if len(files) != n:
        raise AccessError(
            f"--credentials: {len(files)} files for {n} UAV ids (give one per --uav-id, in order)"
        )
    return [argparse.Namespace(**{**vars(args), "credentials": Path(f)}) for f in files]


if __name__ == "__main__":
    raise SystemExit(main())
