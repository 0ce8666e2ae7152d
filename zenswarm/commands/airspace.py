"""Write a seeded large airspace: M swarms of K UAVs on crossing routes over several km (one
scenario TOML, with a communication range so that `launch --interest spatial` applies).

The swarms start separated (every inter-swarm distance ≥ --min-separation) on a wide circle and fly
straight through aim points spread around the centre, so their routes cross at many points
(`zenswarm.airspace` has the geometry).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "generate a large airspace: M swarms of K UAVs on crossing routes (one scenario file)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarms", type=int, default=20, metavar="M", help="number of swarms (default 20)")
    parser.add_argument("--per-swarm", type=int, default=50, metavar="K", help="UAVs per swarm (default 50)")
    parser.add_argument("--seed", type=int, required=True, metavar="S", help="seed of every draw")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.toml", help="scenario file to write")
    parser.add_argument(
        "--start-distance",
        type=float,
        nargs=2,
        default=(1500.0, 2200.0),
        metavar=("MIN", "MAX"),
        help="distance of each swarm from its aim point at t = 0 [m] (default 1500 2200)",
    )
    parser.add_argument(
        "--range", type=float, default=200.0, metavar="M", help="[comm] range written [m] (default 200)"
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="[comm] timeout written: a peer not heard for S seconds is forgotten (default 1)",
    )
    parser.add_argument(
        "--min-separation",
        type=float,
        default=200.0,
        metavar="M",
        help="least inter-swarm distance at t = 0 [m] (default 200)",
    )


def run(args: argparse.Namespace) -> int:
    from zenswarm.airspace import AirspaceConfig, generate_airspace
    from zenswarm.commands.common import number_problem

    for flag, value in (
        ("--range", args.range),
        ("--timeout", args.timeout),
        ("--min-separation", args.min_separation),
    ):
        problem = number_problem(flag, value, 0.0, 1e6, open_lo=True)
        if problem is not None:
            print(f"zenswarm: error: {problem}", file=sys.stderr)
            return 2
    try:
        cfg = AirspaceConfig(
            swarms=args.swarms,
            per_swarm=args.per_swarm,
            start_distance_m=(args.start_distance[0], args.start_distance[1]),
            range_m=args.range,
            timeout_s=args.timeout,
            min_initial_distance_m=args.min_separation,
        )
        text = generate_airspace(args.seed, cfg)
    except ValueError as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2
    try:
        args.out.write_text(text, encoding="utf-8")
    except OSError as exc:
        print(f"zenswarm: error: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({args.swarms} swarms × {args.per_swarm} UAVs, seed {args.seed})")
    return 0
