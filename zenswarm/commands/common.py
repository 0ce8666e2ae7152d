"""Helpers shared by the subcommands: reporting bad input the CLI way, the link-condition flags."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import msgspec

from zenswarm.comm import CommError, CommParams, comm_with
from zenswarm.params import ParamsError
from zenswarm.scenario import Scenario, ScenarioError, load_run_scenario


def bad_input(message: str) -> int:
    """Print `zenswarm: error: message` to stderr; the exit code of bad input (2)."""
    print(f"zenswarm: error: {message}", file=sys.stderr)
    return 2


def load_or_report(path: Path, params_path: Path | None) -> Scenario | None:
    """`zenswarm.scenario.load_run_scenario`, or None after printing `zenswarm: error: …` to stderr."""
    try:
        return load_run_scenario(path, params_path)
    except (ScenarioError, ParamsError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return None


COMM_FLAGS: dict[str, tuple[str, type, str]] = {
    "delay": ("S", float, "mean message delay [s]"),
    "delay_jitter": ("S", float, "per-message delay uniform in [delay - S, delay + S], clipped at 0"),
    "loss": ("P", float, "independent message loss probability in [0, 1]"),
    "loss_ratio": ("P", float, "distance-dependent loss: min(1, P*(d/loss_distance)^2)"),
    "loss_distance": ("M", float, "distance scale of --loss-ratio [m]"),
    "range": ("M", float, "communication range [m]; beyond it nothing is received"),
    "noise": ("M", float, "std of the Gaussian noise per position component of a received state [m]"),
    "velocity_noise": ("MPS", float, "std of the Gaussian noise per velocity component [m/s]"),
    "period": ("TICKS", int, "a UAV broadcasts its state every TICKS ticks"),
    "timeout": ("S", float, "forget a peer whose freshest state is older than S seconds"),
}
"""The link-condition flags of `simulate` and `launch` (the `[comm]` keys): metavar, type, help."""


def add_comm_arguments(parser: argparse.ArgumentParser) -> None:
    """The link-condition flags (`zenswarm.comm.CommParams`; they win over the scenario's
    `[comm]` table) and `--seed`."""
    group = parser.add_argument_group(
        "communication model (default: the scenario's [comm], else perfect links)"
    )
    for name, (metavar, kind, text) in COMM_FLAGS.items():
        group.add_argument(f"--{name.replace('_', '-')}", type=kind, metavar=metavar, default=None, help=text)
    group.add_argument(
        "--prediction",
        choices=["none", "constant_velocity"],
        default=None,
        help="use a held peer state as is, or moved at its velocity to the decision's tick",
    )
    group.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the communication model (default: the scenario's, else 0)",
    )


def apply_comm_arguments(scenario: Scenario, args: argparse.Namespace) -> Scenario | None:
    """`scenario` with the link-condition flags and `--seed` applied, or None after printing
    `zenswarm: error: --delay: …` to stderr."""
    changes = {name: getattr(args, name) for name in [*COMM_FLAGS, "prediction"]}
    try:
        comm = comm_with(scenario.comm, changes)
    except CommError as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return None
    return scenario.with_comm(comm, scenario.seed if args.seed is None else args.seed)


def comm_summary(scenario: Scenario) -> str:
    """The effective link conditions in one line (`perfect links` when they are)."""
    comm = scenario.comm
    if comm.perfect:
        return "perfect links"
    default = CommParams()
    changed = [
        f"{name}={value}"
        for name, value in msgspec.structs.asdict(comm).items()
        if value != getattr(default, name)
    ]
    return f"links {', '.join(changed)}"


def run_info(scenario: Scenario) -> dict[str, Any]:
    """The link conditions and seed as metrics.json records them."""
    return {"comm": msgspec.structs.asdict(scenario.comm), "seed": scenario.comm_seed}
