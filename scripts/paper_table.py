"""Print the paper-vs-zenswarm table from the metrics.json of finished runs.

Usage: python scripts/paper_table.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

PAPER_MIN_M = {"paper-1": 15.03, "paper-2": 15.02, "paper-3": 15.04, "paper-4": 15.03}


def main(argv: list[str]) -> int:
    rows = []
    for d in argv:
        m = json.loads((Path(d) / "metrics.json").read_text())
        key = "-".join(m["scenario"].split("-")[:2])
        pair = "-".join(m["min_inter_swarm_pair"] or ["?"])
        rows.append(
            f"| {m['scenario']} | {m['engine']} | {PAPER_MIN_M.get(key, float('nan')):.2f} | "
            f"{m['min_inter_swarm_distance_m']:.2f} ({pair}, {m['min_inter_swarm_time_s']:.1f} s) | "
            f"{m['min_intra_swarm_distance_m']:.2f} | {m['violations']} | {m['all_arrived']} | "
            f"{100 * m['max_path_overhead']:.1f} % | {m['t_end_s']:.1f} s |"
        )
    print(
        "| scenario | runtime | paper min (m) | min inter-swarm (pair, t) | min intra (t≥20 s) | "
        "violations | all arrived | path overhead | t_end |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
