"""`zenswarm` command line: dispatches to one module per subcommand, each imported by name from
`COMMANDS` when the parser is built (they defer zenoh, matplotlib and cma to `run`).

Each module in `COMMANDS` defines `HELP: str`, `add_arguments(parser)` and `run(args) -> int`.
Exit codes: 0 success, 1 the run failed (e.g. a process died), 2 bad input (message on stderr).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMANDS: dict[str, str] = {
    "battery": "zenswarm.commands.battery",
    "battery-run": "zenswarm.commands.battery_run",
    "simulate": "zenswarm.commands.simulate",
    "optimize": "zenswarm.commands.optimize",
    "evaluate": "zenswarm.commands.evaluate",
    "launch": "zenswarm.commands.launch",
    "report": "zenswarm.commands.report",
    "check-rule": "zenswarm.commands.check_rule",
    "sweep": "zenswarm.commands.sweep",
    "credentials": "zenswarm.commands.credentials",
    "certs": "zenswarm.commands.certs",
    "airspace": "zenswarm.commands.airspace",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="zenswarm",
        description="Self-organizing UAV swarms with inter-swarm CPA collision avoidance.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(name, help=module.HELP, description=module.__doc__)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args._run(args)
    except KeyboardInterrupt:
        print("zenswarm: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    raise SystemExit(main())
