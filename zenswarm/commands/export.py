"""Export a run folder for other tools: MCAP with typed channels per UAV and for metrics (opens
in Foxglove), or CSV / Parquet in long form (one row per UAV per sample; pandas reads either).

The states come from the folder's `states.log` where there is one (a `launch`; so a run that
crashed before writing trajectory.npz exports too), else from its `trajectory.npz` (a `simulate`).
Needs the optional packages: pip install 'zenswarm[export]'.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Final

HELP = "export a run as MCAP (Foxglove), CSV or Parquet"
NEEDS: Final = {"mcap": ("mcap",), "csv": ("pandas",), "parquet": ("pandas", "pyarrow")}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="RUN", help="run folder (from launch or simulate)")
    parser.add_argument("--format", choices=sorted(NEEDS), required=True, help="file format")
    parser.add_argument("--out", type=Path, metavar="FILE", help="output file (default: RUN/states.FORMAT)")


def run(args: argparse.Namespace) -> int:
    from zenswarm.commands.common import bad_input

    for module in NEEDS[args.format]:
        try:
            importlib.import_module(module)
        except ImportError:
            return bad_input(f"export --format {args.format} needs {module}: pip install 'zenswarm[export]'")

    from zenswarm.analysis.outputs import TRAJECTORY_FILE, read_trajectory
    from zenswarm.analysis.recorder import LOG_FILE, trajectory_from_log
    from zenswarm.export.foxglove import mcap_bytes
    from zenswarm.export.tables import csv_bytes, parquet_bytes
    from zenswarm.files import atomic_write

    folder: Path = args.dir
    log, npz = folder / LOG_FILE, folder / TRAJECTORY_FILE
    if not log.is_file() and not npz.is_file():
        return bad_input(f"{folder}: neither {LOG_FILE} nor {TRAJECTORY_FILE} (not a zenswarm run folder?)")
    try:
        traj = trajectory_from_log(log) if log.is_file() else read_trajectory(npz)
    except ValueError as exc:
        return bad_input(str(exc) if log.is_file() else f"{npz}: unreadable ({exc})")  # read_log names it
    except (KeyError, OSError, EOFError) as exc:
        return bad_input(f"{log if log.is_file() else npz}: unreadable ({exc})")
    out: Path = args.out or folder / f"states.{args.format}"
    data = {"mcap": mcap_bytes, "csv": csv_bytes, "parquet": parquet_bytes}[args.format](traj)
    try:
        atomic_write(out, data)
    except OSError as exc:
        return bad_input(f"--out {out}: {exc.strerror or exc}")
    n_t, n = traj.position.shape[:2]
    source = LOG_FILE if log.is_file() else TRAJECTORY_FILE
    print(f"wrote {out} ({n} UAVs × {n_t} samples from {source})")
    return 0
