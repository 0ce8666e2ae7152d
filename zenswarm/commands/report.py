"""Rebuild a run folder's metrics.json, trajectory.npz and figures from its recording.

A folder written by `zenswarm launch` holds `states.log` (every message as recorded); the outputs
are rebuilt from it, so this also completes the outputs of a run that crashed. A folder with
only a trajectory.npz (from `zenswarm simulate`) is re-rendered from that.
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "re-render metrics.json and the figures of a run folder from its recording"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="DIR", help="run folder (from launch or simulate)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def run(args: argparse.Namespace) -> int:
    from zenswarm.analysis.recorder import print_report

    return print_report(args.dir, plots=not args.no_plots, prog="zenswarm")
