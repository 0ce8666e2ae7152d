"""The table of docs/avoidance-study/intra-swarm.md §7 from sweep folders' results.csv.

    python docs/avoidance-study/a2_table.py runs/a2-mate-guard-perfect runs/a2-mate-guard-limits \\
        runs/a2-mate-guard-perfect-seed1 runs/a2-mate-guard-limits-seed1 runs/a2-mate-guard-off-limits

One row per (folder, link point): the battery seed (from the scene names), the rule (vo with or
without the mate guard, from `avoidance.k_mate`), the scenes whose same-swarm minimum after 20 s is
below d0 (A2), the worst of them, the scenes with an inter-swarm pair below d0 and the worst
inter-swarm minimum, arrivals, and the median / max over scenes of the largest path overhead of a
UAV (A4). Distances in m.
"""

from __future__ import annotations

import argparse
import csv
import statistics
from collections import defaultdict
from pathlib import Path

D0 = 15.0
LINK_KEYS = ("delay", "delay_jitter", "loss", "noise")


def links_of(row: dict[str, str]) -> str:
    """'perfect', or 'delay ± jitter s, loss %, noise m' of a row's link point."""
    if not row.get("delay", ""):
        return "perfect"
    delay, jitter, loss, noise = (float(row.get(k) or 0.0) for k in LINK_KEYS)
    return f"{delay:g} s ± {jitter:g} s, {100 * loss:g} % loss, {noise:g} m noise"


def rule_of(row: dict[str, str]) -> str:
    """'mate guard' or 'no mate guard' (vo's default is the guard: an empty k_mate means it)."""
    k = row.get("avoidance.k_mate", "")
    return "no mate guard" if k and float(k) == 0.0 else "mate guard"


def worst(rows: list[dict[str, str]], key: str) -> tuple[float, str]:
    """The smallest `key` over `rows` and the scene it is in."""
    row = min(rows, key=lambda r: float(r[key]))
    return float(row[key]), row["scenario"]


def line(folder: Path, links: str, rule: str, rows: list[dict[str, str]]) -> str:
    """One table row for the runs `rows` of one link point."""
    battery = rows[0]["scenario"].split("-")[1].lstrip("s")
    a2 = sum(float(r["min_intra_swarm_distance_m"]) < D0 for r in rows)
    intra, intra_at = worst(rows, "min_intra_swarm_distance_m")
    violating = sum(int(r["violations"]) > 0 for r in rows)
    inter, inter_at = worst(rows, "min_inter_swarm_distance_m")
    arrived = sum(r["all_arrived"] == "True" for r in rows)
    over = [100.0 * float(r["max_path_overhead"]) for r in rows]
    cells = [
        links,
        battery,
        rule,
        f"{a2}/{len(rows)}",
        f"{intra:.2f} m ({intra_at})",
        f"{violating}",
        f"{inter:.2f} m ({inter_at})",
        f"{arrived}/{len(rows)}",
        f"{statistics.median(over):.1f} % / {max(over):.1f} %",
        folder.name,
    ]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    args = ap.parse_args()
    print(
        "| links | battery seed | vo | scenes with A2 < 15 m | worst intra (t ≥ 20 s) | scenes with an "
        "inter-swarm pair < 15 m | worst inter | all arrived | median / max path overhead | sweep |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for folder in args.folders:
        with open(folder / "results.csv", newline="") as f:
            groups: dict[tuple[float, float, str, str], list[dict[str, str]]] = defaultdict(list)
            for row in csv.DictReader(f):
                delay = float(row.get("delay") or -1.0)  # perfect links first
                groups[(delay, float(row.get("loss") or 0.0), links_of(row), rule_of(row))].append(row)
        for (_, _, links, rule), rows in sorted(groups.items()):
            print(line(folder, links, rule, rows))


if __name__ == "__main__":
    main()
