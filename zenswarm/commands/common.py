"""Helpers shared by the subcommands: reporting bad input the CLI way, the link-condition flags."""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import msgspec

from zenswarm.bounds import MAX_SEED
from zenswarm.comm import CommError, CommParams, comm_with
from zenswarm.params import ParamsError
from zenswarm.scenario import Scenario, ScenarioError, load_run_scenario


def bad_input(message: str) -> int:
    """Print `zenswarm: error: message` to stderr; the exit code of bad input (2)."""
    print(f"zenswarm: error: {message}", file=sys.stderr)
    return 2


def number_problem(
    flag: str, value: float | None, lo: float, hi: float, *, open_lo: bool = False
) -> str | None:
    """Why the flag's `value` is not a finite number in [lo, hi] (or (lo, hi] with `open_lo`), or None."""
    if value is None:
        return None
    low_ok = value > lo if open_lo else value >= lo
    if not math.isfinite(value) or not low_ok or value > hi:
        return f"{flag} must be a finite number in {'(' if open_lo else '['}{lo:g}, {hi:g}], got {value!r}"
    return None


def prepare_out(out: Path) -> bool:
    """Create the output folder `out` and check that a file can be written in it; False after
    printing `zenswarm: error: …` (an existing file, a read-only or unreachable folder)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        bad_input(f"--out {out}: exists and is not a folder")
        return False
    except NotADirectoryError:
        bad_input(f"--out {out}: a parent is a file, not a folder")
        return False
    except (OSError, ValueError) as exc:
        bad_input(f"--out {out}: cannot create the folder ({getattr(exc, 'strerror', None) or exc})")
        return False
    if not out.is_dir():
        bad_input(f"--out {out}: exists and is not a folder")
        return False
    try:
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        bad_input(f"--out {out}: cannot write in this folder ({exc.strerror})")
        return False
    return True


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


def load_run_or_report(args: argparse.Namespace) -> Scenario | None:
    """The scenario of `simulate`/`launch`: `args.scenario` with `--params`, then the link-condition
    flags and `--seed` applied; or None after printing the one-line error."""
    loaded = load_or_report(args.scenario, args.params)
    return None if loaded is None else apply_comm_arguments(loaded, args)


def apply_comm_arguments(scenario: Scenario, args: argparse.Namespace) -> Scenario | None:
    """`scenario` with the link-condition flags and `--seed` applied, or None after printing
    `zenswarm: error: --delay: …` to stderr."""
    changes = {name: getattr(args, name) for name in [*COMM_FLAGS, "prediction"]}
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        bad_input(f"--seed must be in [0, {MAX_SEED}], got {args.seed}")
        return None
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
