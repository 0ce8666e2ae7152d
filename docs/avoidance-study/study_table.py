"""The table and figures of docs/avoidance-study/study.md from the study's results.csv.

    python docs/avoidance-study/study_table.py runs/study

(after `zenswarm sweep scenarios/sweeps/study.toml --out runs/study`; `scripts/study` runs both).

Rewrites the tables between the `<!-- study-table -->` markers of study.md and the figures in
docs/avoidance-study/study/. One row per (scene set, link condition, rule): the paper scenes and the
generated encounters apart; a rule is named by its `--params` file (`study/vo.toml` → vo). A link
condition is the one setting that differs from perfect links (the sweep's `[axes]`). Per seed counts
are written s0 · s1 · s2, so the spread over the link seeds shows. A group with fewer runs than the
plan (an unfinished sweep) says so in its runs column, and then only the (scene, seed) runs that
every group has flown are counted, so that the groups compare the same runs. matplotlib (Agg) is
imported here only.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import statistics
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

HERE = Path(__file__).resolve().parent
DOC = HERE / "study.md"
FIGURES = HERE / "study"
D0 = 15.0
RULES = ("paper", "optimized", "vo-no-allowance", "vo")
COLOURS = {"paper": "tab:red", "optimized": "tab:orange", "vo-no-allowance": "tab:blue", "vo": "tab:green"}
AXES = {  # comm key: (label, unit, scale of the shown value)
    "delay": ("delay", "s", 1.0),
    "loss": ("loss", "%", 100.0),
    "noise": ("position noise σ", "m", 1.0),
    "range": ("range", "m", 1.0),
}
Row = dict[str, str]


def rule_of(row: Row) -> str:
    return Path(row["params"]).stem


def condition_of(row: Row) -> tuple[str, str]:
    """(axis, value) of the one setting that differs from perfect links; ("", "") for perfect."""
    for key in AXES:
        value = row.get(key, "")
        if value not in ("", "0.0", "0", "none"):
            return key, value
    return "", ""


def label_of(condition: tuple[str, str]) -> str:
    key, value = condition
    if not key:
        return "perfect"
    name, unit, scale = AXES[key]
    shown = float(value) * scale
    return f"{name} {shown:g} {unit}"


def scene_set(row: Row) -> str:
    return "battery" if row["source"].startswith("battery") else "paper"


def per_seed(rows: list[Row], test: Callable[[Row], bool], seeds: list[str]) -> str:
    counts = [sum(1 for r in rows if r["seed"] == s and test(r)) for s in seeds]
    return " · ".join(str(c) for c in counts)


def inter(r: Row) -> float:
    return float(r["min_inter_swarm_distance_m"] or "inf")


def intra(r: Row) -> float:
    return float(r["min_intra_swarm_distance_m"] or "inf")


def violates(r: Row) -> bool:
    return int(r["violations"]) > 0


def intra_violates(r: Row) -> bool:
    return intra(r) < D0


def overheads(rows: list[Row]) -> list[float]:
    return sorted(float(r["max_path_overhead"]) for r in rows)


def load(folder: Path) -> tuple[list[Row], dict[str, object]]:
    """The rows of results.csv that every group of the plan has (all of them once it is complete)."""
    with (folder / "results.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    plan = json.loads((folder / "sweep.json").read_text(encoding="utf-8"))
    runs: dict[tuple[tuple[str, str], str], set[tuple[str, str]]] = defaultdict(set)
    for r in rows:
        runs[(condition_of(r), rule_of(r))].add((r["scenario"], r["seed"]))
    n_groups = len({(condition_of(g), rule_of(g)) for g in plan_rows(plan)})
    common = set.intersection(*runs.values()) if len(runs) == n_groups else set()
    return [r for r in rows if (r["scenario"], r["seed"]) in common], plan


def plan_rows(plan: dict[str, object]) -> list[Row]:
    """The grid values of every planned run as rows (`params` and the axes)."""
    return [
        {"params": run["values"]["params"], **{k: str(run["values"].get(k, "")) for k in AXES}}
        for run in plan["runs"]  # type: ignore[attr-defined]
    ]


def order(c: tuple[str, str]) -> tuple[int, float]:
    return (list(AXES).index(c[0]) if c[0] else -1, float(c[1] or 0))


def tables(rows: list[Row], plan: dict[str, object]) -> str:
    seeds = [str(s) for s in plan["seeds"]]  # type: ignore[attr-defined]
    planned: dict[tuple[str, tuple[str, str], str], int] = defaultdict(int)
    sources = {s["name"]: s["source"] for s in plan["scenes"]}  # type: ignore[attr-defined]
    for run in plan["runs"]:  # type: ignore[attr-defined]
        r = {"params": run["values"]["params"], **{k: str(run["values"].get(k, "")) for k in AXES}}
        planned[(scene_set({"source": sources[run["scenario"]]}), condition_of(r), rule_of(r))] += 1
    groups: dict[tuple[str, tuple[str, str], str], list[Row]] = defaultdict(list)
    for r in rows:
        groups[(scene_set(r), condition_of(r), rule_of(r))].append(r)
    conditions = sorted({c for _, c, _ in planned}, key=order)
    out = []
    for which, title in (("paper", "The paper scenes (4 × 3 seeds)"), ("battery", "Generated encounters")):
        out += [
            f"**{title}.** Runs: flown (of planned). Per seed: s{' · s'.join(seeds)}.",
            "",
            "| links | rule | runs | runs with an inter-swarm pair < 15 m, per seed | worst min inter-swarm "
            "| median min inter-swarm | runs with intra < 15 m (t ≥ 20 s), per seed | worst min intra "
            "| all arrived | median / max path overhead |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in conditions:
            for rule in RULES:
                key = (which, c, rule)
                if key not in planned:
                    continue
                g = groups.get(key, [])
                n = f"{len(g)}" if len(g) == planned[key] else f"{len(g)} (of {planned[key]})"
                if not g:
                    out.append(f"| {label_of(c)} | {rule} | {n} | | | | | | | |")
                    continue
                over = overheads(g)
                bad, bad_intra = per_seed(g, violates, seeds), per_seed(g, intra_violates, seeds)
                out.append(
                    f"| {label_of(c)} | {rule} | {n} | {sum(map(violates, g))}: {bad} "
                    f"| {min(map(inter, g)):.2f} m | {statistics.median(map(inter, g)):.2f} m "
                    f"| {sum(map(intra_violates, g))}: {bad_intra} "
                    f"| {min(map(intra, g)):.2f} m | {sum(r['all_arrived'] == 'True' for r in g)}/{len(g)} "
                    f"| {100 * statistics.median(over):.1f} % / {100 * over[-1]:.1f} % |"
                )
        out.append("")
    return "\n".join(out)


def share(test: Callable[[Row], bool]) -> Callable[[list[Row]], float]:
    return lambda g: 100 * sum(map(test, g)) / len(g)


def figure(rows: list[Row], grid: dict[str, list[object]], which: str, path: Path) -> None:
    """Per axis (rows of panels), per rule (lines): shares of runs that violate, worst distance and
    overhead against the axis's values, the perfect-link point first; bars: the range over seeds."""
    seeds = sorted({r["seed"] for r in rows})
    by: dict[tuple[tuple[str, str], str], list[Row]] = defaultdict(list)
    for r in rows:
        if scene_set(r) == which:
            by[(condition_of(r), rule_of(r))].append(r)
    metrics = (
        ("runs with an inter-swarm\npair < 15 m [%]", share(violates)),
        ("runs with an intra-swarm\npair < 15 m, t ≥ 20 s [%]", share(intra_violates)),
        ("worst min inter-swarm\ndistance [m]", lambda g: min(map(inter, g))),
        ("median path overhead [%]", lambda g: 100 * statistics.median(overheads(g))),
    )
    fig, axes = plt.subplots(len(AXES), len(metrics), figsize=(15, 12), squeeze=False)
    for i, (key, (name, unit, scale)) in enumerate(AXES.items()):
        values = [str(v) for v in grid.get(key, [])[1:]]  # the first value is the perfect-link one
        points = [("", ""), *((key, v) for v in values)]
        ticks = ["∞" if key == "range" else "0", *(f"{float(v) * scale:g}" for v in values)]
        for j, (title, metric) in enumerate(metrics):
            ax = axes[i][j]
            for n, rule in enumerate(RULES):
                xs, ys, lo, hi = [], [], [], []
                for x, c in enumerate(points):
                    g = by.get((c, rule), [])
                    if not g:
                        continue
                    y = metric(g)
                    per = [metric(s) for s in ([r for r in g if r["seed"] == seed] for seed in seeds) if s]
                    xs.append(x + (n - 1.5) * 0.04)
                    ys.append(y)
                    lo.append(y - min(per))
                    hi.append(max(per) - y)
                if xs:
                    style = {"marker": "o", "ms": 4, "capsize": 2, "color": COLOURS[rule]}
                    ax.errorbar(xs, ys, yerr=[lo, hi], label=rule, **style)
            if j == 2:
                ax.axhline(D0, color="k", ls="--", lw=0.8)
            ax.set_xticks(range(len(points)), ticks)
            ax.set_xlabel(f"{name} [{unit}]")
            if i == 0:
                ax.set_title(title, fontsize=10)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    scenes = "the paper scenes" if which == "paper" else "the generated encounters"
    fig.suptitle(f"Each link condition alone, {scenes} ({len(seeds)} link seeds; bars: range over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="the sweep folder (runs/study)")
    args = ap.parse_args()
    rows, plan = load(args.folder)
    text = DOC.read_text(encoding="utf-8")
    marker = "<!-- study-table -->"
    head, _, rest = text.partition(marker)
    _, _, tail = rest.partition(marker)
    DOC.write_text(f"{head}{marker}\n{tables(rows, plan)}\n{marker}{tail}", encoding="utf-8")
    FIGURES.mkdir(exist_ok=True)
    for which in ("paper", "battery"):
        figure(rows, plan["grid"], which, FIGURES / f"axes-{which}.png")  # type: ignore[arg-type]
    done = len(rows)
    total = len(plan["runs"])  # type: ignore[arg-type]
    print(f"study: {done} of {total} runs; wrote {DOC} and {FIGURES}/axes-{{paper,battery}}.png")
    if re.search(r"\(of \d+\)", DOC.read_text(encoding="utf-8")):
        print("study: some groups are incomplete (the sweep has not finished)")


if __name__ == "__main__":
    main()
