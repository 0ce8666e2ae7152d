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


def report_dir(out_dir: Path, *, plots: bool = True) -> int:
    from analysis.recorder import LOG_FILE, finalize, read_log

    log = out_dir / LOG_FILE
    try:
        if log.is_file():
            contents = read_log(log)
            if contents.torn:
                print(f"zenswarm: note: {log} ends in a torn record (ignored)", file=sys.stderr)
            metrics = finalize(out_dir, plots=plots)
        else:
            from analysis.outputs import render_report

            metrics = render_report(out_dir, plots=plots)
    except (FileNotFoundError, ValueError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2
    from zenswarm.commands.simulate import summary_line

    print(summary_line(metrics))
    print(f"wrote {out_dir}/")
    return 0


def run(args: argparse.Namespace) -> int:
    return report_dir(args.dir, plots=not args.no_plots)
