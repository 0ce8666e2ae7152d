"""Write a seeded battery of multi-swarm encounter scenes (scenario TOML files) to a folder.

Scene i of `--seed S` is reproducible on its own: its file records the scene seed, and
`zenswarm.battery.generate_encounter(numpy.random.default_rng(seed))` redraws it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "generate a seeded battery of multi-swarm encounter scenarios"


def _range(text: str) -> tuple[int, int]:
    """'3-10' or '4' → (3, 10) / (4, 4)."""
    lo, _, hi = text.partition("-")
    try:
        a, b = int(lo), int(hi or lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or MIN-MAX, got {text!r}") from None
    if not 1 <= a <= b:
        raise argparse.ArgumentTypeError(f"expected 1 <= MIN <= MAX, got {text!r}")
    return a, b


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, required=True, metavar="N", help="number of scenes")
    parser.add_argument("--seed", type=int, required=True, metavar="S", help="battery seed")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="output folder (refused if it holds a battery)"
    )
    from zenswarm.commands.common import add_force_argument

    add_force_argument(parser, ["manifest.json", "enc-s*-*.toml"])
    parser.add_argument(
        "--swarms", type=_range, default=(2, 6), metavar="MIN-MAX", help="swarms per scene (default 2-6)"
    )
    parser.add_argument(
        "--uavs", type=_range, default=(3, 10), metavar="MIN-MAX", help="UAVs per swarm (default 3-10)"
    )
    parser.add_argument(
        "--uav-type",
        choices=["random", "fixed_wing", "quadrotor"],
        default="random",
        help="UAV type of every swarm (default: random per swarm)",
    )
    parser.add_argument(
        "--start-distance",
        type=float,
        nargs=2,
        default=(400.0, 600.0),
        metavar=("MIN", "MAX"),
        help="distance of the swarms from the common region at t = 0 [m] (default 400 600)",
    )


def run(args: argparse.Namespace) -> int:
    from zenswarm.battery import EncounterConfig, generate_battery, write_battery

    if args.count < 1:
        print(f"zenswarm: error: --count must be >= 1, got {args.count}", file=sys.stderr)
        return 2
    try:
        config = EncounterConfig(
            n_swarms=args.swarms,
            n_uavs=args.uavs,
            uav_type=args.uav_type,
            start_distance_m=(args.start_distance[0], args.start_distance[1]),
        )
        encounters = generate_battery(args.count, args.seed, config)
    except ValueError as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2
    from zenswarm.commands.common import RunManifest, claim_out
    from zenswarm.manifest import MANIFEST_FILE

    earlier = sorted(p.name for p in args.out.glob("enc-s*-*.toml")) if args.out.is_dir() else []
    out = claim_out(args.out, args.out, force=args.force, outputs=[MANIFEST_FILE, *earlier])
    if out is None:
        return 2
    manifest = RunManifest(
        args,
        out,
        parameters={
            "count": args.count,
            "swarms": list(args.swarms),
            "uavs": list(args.uavs),
            "uav_type": args.uav_type,
            "start_distance_m": list(args.start_distance),
        },
        seeds={"seed": args.seed},
    )
    try:
        paths = write_battery(encounters, out)
    except OSError as exc:
        manifest.finish("failed")
        print(f"zenswarm: error: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    manifest.finish("ok", scenes=len(paths))
    uavs = sum(len(e.scenario.uavs) for e in encounters)
    print(f"wrote {len(paths)} scenes ({uavs} UAVs in total, seed {args.seed}) to {args.out}/")
    return 0
