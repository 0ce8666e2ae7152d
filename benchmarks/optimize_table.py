"""The table of docs/optimize.md: published vs optimized parameters, on validation and paper scenes.

    python -m benchmarks.optimize_table [--optimized zenswarm/optimize/optimized.toml] [--workers 2]

Runs `zenswarm evaluate` (the same code) for `published` and for the optimized parameter file, prints
a Markdown table and writes benchmarks/results/optimize_table.{md,json}. Deterministic: the validation
set is seeded (seed 900000001, never trained on) and the paper scenarios are fixed.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from zenswarm.optimize.evaluation import evaluate
from zenswarm.optimize.scenes import VALIDATION_SEED

ROOT = Path(__file__).resolve().parents[1]
OPTIMIZED = ROOT / "zenswarm" / "optimize" / "optimized.toml"
OUT = ROOT / "benchmarks" / "results"


def _cells(s: dict[str, Any]) -> tuple[str, str, str, str, str]:
    zero = 1.0 - s["violating_scenes"] / s["scenes"]
    dmin = "–" if s["min_inter_m"] is None else f"{s['min_inter_m']:.2f}"
    umin = "–" if s.get("min_intra_m") is None else f"{s['min_intra_m']:.2f}"
    return (
        f"{s['F_mean']:.3f}",
        f"{zero:.0%} ({s['scenes'] - s['violating_scenes']}/{s['scenes']})",
        dmin,
        f"{s.get('intra_violating_scenes', 0)}/{s['scenes']}",
        umin,
    )


def markdown(pub: dict[str, Any], opt: dict[str, Any], opt_name: str) -> str:
    """The table: one row per set, published | optimized columns."""
    head = (
        "| scenes | F published | F optimized | zero inter-swarm violation scenes published | optimized "
        "| worst inter-swarm distance [m] published | optimized "
        "| A2 intra-swarm violating scenes published | optimized "
        "| worst intra-swarm distance t ≥ 20 s [m] published | optimized |"
    )
    lines = [head, "|" + "---|" * 11]
    for name in pub["sets"]:
        a, b = _cells(pub["sets"][name]["summary"]), _cells(opt["sets"][name]["summary"])
        cells = " | ".join(f"{x} | {y}" for x, y in zip(a, b, strict=True))
        lines.append(f"| {name} | {cells} |")
    lines.append("")
    lines.append(
        f"Validation: 50 single-swarm (§4.3) + 50 multi-swarm encounter scenes, seed {VALIDATION_SEED} "
        f"(never trained on); optimized = `{opt_name}`. F = docs/spec/model.md eq 23 × goal-progress "
        "factor (mean over "
        "scenes; see zenswarm/optimize/objective.py); an inter-swarm violation is a pair of different swarms "
        "closer than d0 = 15 m at a sample; an A2 violation a pair of the same swarm closer than 15 m at "
        "t ≥ 20 s (docs/spec/model.md §5.3 A2; paper-2 starts at 10 m, so its t < 20 s is excluded). "
        "Produced by `python -m benchmarks.optimize_table`."
    )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--optimized", type=Path, default=OPTIMIZED)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    pub = evaluate("published", "all", args.workers)
    opt = evaluate(str(args.optimized), "all", args.workers)
    try:
        name = str(args.optimized.resolve().relative_to(ROOT))
    except ValueError:
        name = str(args.optimized)
    text = markdown(pub, opt, name)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "optimize_table.md").write_text(text + "\n", encoding="utf-8")
    (OUT / "optimize_table.json").write_text(
        json.dumps({"published": pub, "optimized": opt}, indent=2) + "\n"
    )
    print(text)
    print(f"\nwrote {OUT / 'optimize_table.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
