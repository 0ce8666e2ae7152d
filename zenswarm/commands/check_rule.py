"""Fly an avoidance rule in every runtime and check that they agree bit for bit.

RULE is a shipped rule ("paper", "vo") or a plug-in "package.module:name" (importable, or found
from the current directory). Each scenario is flown by the engine, the batched engine, the agents'
logic in memory and a real lockstep launch (one process per UAV over Zenoh); every position is
compared with the engine's. Exit 0 when all agree, 1 when one differs, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "check that an avoidance rule flies bit-equal in every runtime (engine, batched, agents, launch)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from zenswarm.conformance import RUNTIMES

    parser.add_argument("rule", metavar="RULE", help='"paper", "vo" or "package.module:name"')
    parser.add_argument(
        "--scenario",
        type=Path,
        action="append",
        metavar="FILE",
        help="scenario file to fly (repeatable; default: scenarios/paper-4.toml)",
    )
    parser.add_argument(
        "--runtime",
        action="append",
        choices=RUNTIMES,
        help=f"runtimes to compare with the engine (repeatable; default: all of {', '.join(RUNTIMES)})",
    )


def run(args: argparse.Namespace) -> int:
    from zenswarm.avoidance import RuleError
    from zenswarm.conformance import RUNTIMES, ConformanceError, check_rule
    from zenswarm.params import ParamsError
    from zenswarm.scenario import ScenarioError

    scenarios = args.scenario or [Path("scenarios/paper-4.toml")]
    try:
        results = check_rule(args.rule, scenarios, runtimes=args.runtime or RUNTIMES)
    except (ScenarioError, ParamsError, RuleError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2
    except ConformanceError as exc:
        print(f"zenswarm: {args.rule} differs between runtimes:\n{exc}", file=sys.stderr)
        return 1
    for c in results:
        print(c.line())
    print(f"{args.rule}: every runtime bit-equal to the engine")
    return 0
