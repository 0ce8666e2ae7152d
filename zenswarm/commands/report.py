"""Rebuild a run folder's metrics.json, trajectory.npz and figures from its recording.

A folder written by `zenswarm launch` holds `states.log` (every message as recorded); the outputs
are rebuilt from it, so this also completes the outputs of a run that crashed. A folder with
only a trajectory.npz (from `zenswarm simulate`) is re-rendered from that.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "re-render metrics.json and the figures of a run folder from its recording"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="DIR", help="run folder (from launch or simulate)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def print_report(out_dir: Path, *, plots: bool = True) -> int:
    """Rebuild `out_dir` (`zenswarm.analysis.recorder.report_dir`), print the summary; the exit code."""
    from zenswarm.analysis.outputs import summary_line
    from zenswarm.analysis.recorder import LOG_FILE, report_dir

    try:
        metrics, torn = report_dir(out_dir, plots=plots)
    except (FileNotFoundError, ValueError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2
    if torn:
        print(f"zenswarm: note: {out_dir / LOG_FILE} ends in a torn record (ignored)", file=sys.stderr)
    print(summary_line(metrics))
    print(f"wrote {out_dir}/")
    return 0


def run(args: argparse.Namespace) -> int:
    return print_report(args.dir, plots=not args.no_plots)
