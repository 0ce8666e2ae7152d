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
    parser.add_argument(
        "--format",
        choices=["png", "pdf", "svg"],
        default="png",
        help="file format of the figures (default png)",
    )
    parser.add_argument(
        "--figsize",
        choices=["default", "column", "page"],
        default="default",
        help="figure width: screen (default), a paper column (3.5 in) or page (7.16 in), fonts 7-8 pt",
    )
    parser.add_argument(
        "--animate",
        action="store_true",
        help="also write animation.gif (and animation.mp4 where ffmpeg is on PATH)",
    )
    parser.add_argument(
        "--animate-every",
        type=int,
        default=10,
        metavar="K",
        help="one animation frame per K samples, and the last (default 10: 1 s of a dt = 0.1 s run)",
    )
    parser.add_argument("--fps", type=int, default=10, help="animation frames per second (default 10)")


def run(args: argparse.Namespace) -> int:
    from zenswarm.analysis.outputs import FigureOptions
    from zenswarm.analysis.recorder import print_report
    from zenswarm.commands.common import bad_input

    if args.animate and args.no_plots:
        return bad_input("--animate draws a figure: it cannot go with --no-plots")
    if args.animate_every < 1:
        return bad_input(f"--animate-every must be >= 1, got {args.animate_every}")
    if not 1 <= args.fps <= 100:
        return bad_input(f"--fps must be in [1, 100], got {args.fps}")
    figures = FigureOptions(
        fmt=args.format,
        size=args.figsize,
        animate_every=args.animate_every if args.animate else None,
        fps=args.fps,
    )
    return print_report(args.dir, plots=not args.no_plots, prog="zenswarm", figures=figures)
