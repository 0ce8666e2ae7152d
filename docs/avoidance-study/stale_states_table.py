"""The table of docs/avoidance-study/stale-states.md from sweep folders' results.csv.

    python docs/avoidance-study/stale_states_table.py runs/stale-states-perfect runs/stale-states \\
        runs/stale-states-delay runs/stale-states-loss

One row per (scene set, link conditions, rule): the paper scenes and the generated encounters
apart. The rule column reads `vo` with k_age = k_noise = 0 as "vo (before)", the rule before it knew
the age of a state (bit for bit), and the default k_age = 1, k_noise = 2 as "vo (new)"; a file
without those columns comes from a sweep that did not vary them, which means the default (new) rule,
unless it is given with `--before` (a folder flown with the code before ages, commit 71ddb78).
"""

from __future__ import annotations

import argparse
import csv
import statistics
from collections import defaultdict
from pathlib import Path

D0 = 15.0


def rule_of(row: dict[str, str], before: bool) -> str:
    if row["avoidance"] == "paper":
        return "paper"
    k = (row.get("avoidance.k_age", ""), row.get("avoidance.k_noise", ""))
    if k == ("", ""):
        return "vo (before)" if before else "vo (new)"
    if k == ("0.0", "0.0"):
        return "vo (before)"
    if k == ("1.0", "2.0"):
        return "vo (new)"
    return f"vo (k_age {k[0]}, k_noise {k[1]})"


def links_of(row: dict[str, str]) -> str:
    delay = row.get("delay", "")
    if not delay:
        return "perfect"
    jitter, loss, noise = (row.get(k, "0") for k in ("delay_jitter", "loss", "noise"))
    return f"{delay} s ± {jitter} s, loss {loss}, noise {noise} m"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--before", nargs="*", type=Path, default=[], help="folders flown with the code before")
    args = ap.parse_args()
    groups: dict[tuple[str, str, str], list[dict[str, str]]] = defaultdict(list)
    for folder in [*args.folders, *args.before]:
        before = folder in args.before
        with open(folder / "results.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        for row in rows:
            scene_set = "battery" if row["source"].startswith("battery") else "paper (4)"
            links = links_of(row)
            rule = rule_of(row, before)
            if links == "perfect" and rule.startswith("vo"):
                rule = "vo (before = new)"  # every state fresh: the allowance is 0, bit for bit
            groups[(scene_set, links, rule)].append(row)
    print(
        "| scenes | links | rule | min inter-swarm (worst scene) | median scene min | scenes with "
        "violations | violation pair-steps | min intra t ≥ 20 s | scenes with intra < 15 m | all arrived "
        "| max path overhead |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    order = {"perfect": "0"}
    for (scene_set, links, rule), rows in sorted(
        groups.items(), key=lambda kv: (kv[0][0][0] != "p", order.get(kv[0][1], kv[0][1]), kv[0][2])
    ):
        inter = [float(r["min_inter_swarm_distance_m"] or "inf") for r in rows]
        intra = [float(r["min_intra_swarm_distance_m"] or "inf") for r in rows]
        viol = [int(r["violations"]) for r in rows]
        worst = min(range(len(rows)), key=lambda n: inter[n])
        name = scene_set if scene_set.startswith("paper") else f"battery ({len(rows)})"
        print(
            f"| {name} | {links} | {rule} | {inter[worst]:.2f} m ({rows[worst]['scenario'][:11]}) "
            f"| {statistics.median(inter):.2f} m | {sum(v > 0 for v in viol)} | {sum(viol)} "
            f"| {min(intra):.2f} m | {sum(d < D0 for d in intra)} "
            f"| {sum(r['all_arrived'] == 'True' for r in rows)}/{len(rows)} "
            f"| {100 * max(float(r['max_path_overhead']) for r in rows):.1f} % |"
        )


if __name__ == "__main__":
    main()
