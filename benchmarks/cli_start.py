"""How long `zenswarm --help` (and one command's `--help`) takes to start, median of N runs.

python -m benchmarks.cli_start [--runs N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

CASES = {"zenswarm --help": ["--help"], "zenswarm simulate --help": ["simulate", "--help"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    for label, argv in CASES.items():
        times = []
        for _ in range(args.runs):
            start = time.monotonic()
            subprocess.run([sys.executable, "-m", "zenswarm.cli", *argv], check=True, capture_output=True)
            times.append(time.monotonic() - start)
        print(f"{label}: median {statistics.median(times):.3f} s, min {min(times):.3f} s ({args.runs} runs)")


if __name__ == "__main__":
    main()
