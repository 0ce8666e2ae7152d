"""`zenswarm` command line: dispatches to one module per subcommand, named in `COMMANDS`.

Building the parser imports nothing heavy: each command's one-line help is in `HELPS`, and only the
module of the command invoked is imported (with its arguments), so `zenswarm --help` starts fast.
Each module in `COMMANDS` defines `HELP: str`, `add_arguments(parser)` and `run(args) -> int`
(deferring zenoh, matplotlib and cma to `run`). Every `--help` shows the options' defaults.
Exit codes: 0 success, 1 the run failed (e.g. a process died), 2 bad input (message on stderr).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from zenswarm import __version__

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
    "params": "zenswarm.commands.params",
    "echo": "zenswarm.commands.echo",
    "view": "zenswarm.commands.view",
    "export": "zenswarm.commands.export",
    "dump": "zenswarm.commands.dump",
    "airspace": "zenswarm.commands.airspace",
}

HELPS: dict[str, str] = {
    "battery": "generate a seeded battery of multi-swarm encounter scenarios",
    "battery-run": "run a battery folder of scenarios in parallel; print a table and the pass rate",
    "simulate": "run a scenario in-process (vectorised engine)",
    "optimize": "optimise parameters with CMA-ES (checkpointed; --resume continues)",
    "evaluate": "fitness and inter-swarm safety of a parameter set (validation set, paper scenarios)",
    "launch": "run a scenario distributed: router, clock, recorder and one process per UAV",
    "report": "re-render metrics.json and the figures of a run folder from its recording",
    "check-rule": (
        "check that an avoidance rule flies bit-equal in every runtime (engine, batched, agents, launch)"
    ),
    "sweep": (
        "fly a grid over scenarios, batteries, seeds and parameters; results.csv (resumable) and figures"
    ),
    "credentials": "write a run's router config and per-service credentials (for docker or several hosts)",
    "certs": "make a throw-away CA, the router's and every principal's TLS certificates",
    "params": "list every parameter key with its unit, default, bounds and meaning",
    "echo": "print a run's live messages as JSON lines (like ros2 topic echo)",
    "view": "serve a live 3D view of a run in the browser (rerun's web viewer)",
    "export": "export a run as MCAP (Foxglove), CSV or Parquet",
    "dump": "print a run's states.log as JSON lines",
    "airspace": "generate a large airspace: M swarms of K UAVs on crossing routes (one scenario file)",
}
"""Each command's one-line help for `zenswarm --help` (its module's `HELP`), without importing it;
a command missing here is imported to read it."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default unless it has none (None, a plain flag's False) or its help
    already names it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.default is None or action.default is False or action.default == argparse.SUPPRESS:
            return action.help
        if "default" in text.lower():
            return action.help
        return super()._get_help_string(action)


def _invoked(argv: Sequence[str]) -> str | None:
    """The subcommand that `argv` invokes (the first argument that names one), or None."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with `argv`, only the command it invokes gets its arguments (None: every command)."""
    parser = argparse.ArgumentParser(
        prog="zenswarm",
        description="Self-organizing UAV swarms with inter-swarm CPA collision avoidance.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"zenswarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = None if argv is None else _invoked(argv)
    for name, module_name in COMMANDS.items():
        if argv is not None and name != chosen and name in HELPS:
            sub.add_parser(name, help=HELPS[name], formatter_class=HelpFormatter)
            continue
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(
            name, help=module.HELP, description=module.__doc__, formatter_class=HelpFormatter
        )
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv).parse_args(argv)
    args._argv = ["zenswarm", *argv]  # for the run's manifest.json
    try:
        code: int = args._run(args)
    except KeyboardInterrupt:
        print("zenswarm: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    raise SystemExit(main())
