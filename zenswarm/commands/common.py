"""Helpers shared by the subcommands: reporting bad input the CLI way, the link-condition flags, the
output folder of a run (never silently over an earlier run: `claim_out`) and its `manifest.json`
(`RunManifest`)."""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import msgspec

from zenswarm.bounds import MAX_SEED
from zenswarm.comm import CommError, CommParams, comm_with
from zenswarm.manifest import MANIFEST_FILE, build_manifest, environment, file_digest, write_manifest
from zenswarm.params import ParamsError, params_table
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


RUN_OUTPUTS: tuple[str, ...] = (
    MANIFEST_FILE,
    "metrics.json",
    "trajectory.npz",
    "states.log",
    "trajectories.png",
    "distances.png",
    "realtime.png",
    "pids.json",
    "logs",
    "secrets",
)
"""What `simulate` and `launch` write into a run folder: a folder holding any of them holds an
earlier run, which `claim_out` refuses unless --force (which removes these, and nothing else)."""


def add_force_argument(parser: argparse.ArgumentParser, outputs: Iterable[str] = RUN_OUTPUTS) -> None:
    """`--force`: replace an earlier run in --out (its outputs `outputs` are removed first)."""
    parser.add_argument(
        "--force",
        action="store_true",
        help=f"replace an earlier run in --out: remove its {', '.join(outputs)} first",
    )


def earlier_run(out: Path, outputs: Iterable[str] = RUN_OUTPUTS) -> list[str]:
    """The outputs of an earlier run that `out` holds (none if it is not a folder)."""
    return [name for name in outputs if (out / name).exists() or (out / name).is_symlink()]


def fresh_folder(default: Path, outputs: Iterable[str] = RUN_OUTPUTS) -> Path:
    """`default`, or the first of `default-2`, `default-3`, … that holds no earlier run."""
    outputs = tuple(outputs)
    candidate, n = default, 1
    while earlier_run(candidate, outputs):
        n += 1
        candidate = default.with_name(f"{default.name}-{n}")
    return candidate


def claim_out(
    out: Path | None, default: Path, *, force: bool, outputs: Iterable[str] = RUN_OUTPUTS
) -> Path | None:
    """The folder a run writes to, created and writable; None after printing the one-line error.

    An explicit `--out` that holds an earlier run is refused unless `force`, which removes that
    run's `outputs` (nothing else). Without `--out` the run goes to `default`, or to a fresh
    `default-N` if that holds an earlier run (said on stderr): an earlier run is never overwritten
    or mixed with a new one.
    """
    outputs = tuple(outputs)
    if out is None:
        out = fresh_folder(default, outputs)
        if out != default:
            print(f"zenswarm: note: {default} holds an earlier run; writing to {out}", file=sys.stderr)
    else:
        found = earlier_run(out, outputs)
        if found and not force:
            bad_input(
                f"--out {out}: holds an earlier run ({', '.join(found)}); "
                "give a new folder, or --force to replace it"
            )
            return None
        for name in found:
            path = out / name
            try:
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path)
                else:
                    path.unlink()
            except OSError as exc:
                bad_input(f"--out {out}: cannot remove the earlier {name} ({exc.strerror})")
                return None
    return out if prepare_out(out) else None


class RunManifest:
    """The `manifest.json` of a run: written when it starts (outcome "running") and again by
    `finish` (its outcome and wall time). A write that fails is a note, never the run's failure."""

    def __init__(
        self,
        args: argparse.Namespace,
        out: Path,
        *,
        parameters: dict[str, Any] | None,
        seeds: dict[str, Any],
        inputs: Iterable[Path | None] = (),
        extra: dict[str, Any] | None = None,
    ) -> None:
        self.out = out
        self.command = str(getattr(args, "command", None) or "")
        self.argv = list(getattr(args, "_argv", None) or sys.argv)
        self.parameters = parameters
        self.seeds = seeds
        self.inputs = {str(p): file_digest(p) for p in inputs if p is not None}
        self.extra = dict(extra or {})
        self.started = datetime.now(UTC)
        self._t0 = time.monotonic()
        self.env = environment()
        self._write("running", None)

    def finish(self, outcome: str, **extra: Any) -> None:
        """Record how the run ended ("ok", or what ended it) and its wall time."""
        self.extra.update(extra)
        self._write(outcome, time.monotonic() - self._t0)

    def _write(self, outcome: str, wall_s: float | None) -> None:
        doc = build_manifest(
            command=self.command,
            argv=self.argv,
            parameters=self.parameters,
            seeds=self.seeds,
            inputs=self.inputs,
            started=self.started,
            wall_s=wall_s,
            outcome=outcome,
            env=self.env,
            extra=self.extra,
        )
        try:
            write_manifest(self.out, doc)
        except OSError as exc:
            print(
                f"zenswarm: note: cannot write {self.out / MANIFEST_FILE} ({exc.strerror})", file=sys.stderr
            )


def scenario_manifest(args: argparse.Namespace, out: Path, scenario: Scenario, **extra: Any) -> RunManifest:
    """The manifest of a run of `scenario` (`simulate`, `launch`): every parameter, the link
    conditions, the seed, the scenario and `--params` files."""
    return RunManifest(
        args,
        out,
        parameters={"params": params_table(scenario.params), "comm": msgspec.structs.asdict(scenario.comm)},
        seeds={"seed": scenario.seed, "comm_seed": scenario.comm_seed},
        inputs=[getattr(args, "scenario", None), getattr(args, "params", None)],
        extra={"scenario": scenario.name, **extra},
    )


def load_or_report(path: Path, params_path: Path | None) -> Scenario | None:
    """`zenswarm.scenario.load_run_scenario`, or None after printing `zenswarm: error: …` to stderr."""
    try:
        scenario = load_run_scenario(path, params_path)
    except (ScenarioError, ParamsError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return None
    for note in scenario.notes:
        print(f"zenswarm: note: {note}", file=sys.stderr)
    return scenario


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
