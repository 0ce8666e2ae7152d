"""Regenerate scenarios/*.toml from the paper's tables (docs/spec/paper-scenarios.toml).

Usage: python scripts/make_paper_scenarios.py [PAPER_TOML] [OUT_DIR]
Writes paper-1..4 (UAV5 at z = -6, defect S1), paper-1..4-printed (z = +6 as printed), t1..t6.
"""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

LABELS = {1: "A", 2: "B", 3: "C"}
SLUGS = {1: "head-on", 2: "stacked-head-on", 3: "crossing", 4: "three-swarms"}


def _vec(v: list[float]) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def _scenario(
    name: str, description: str, t_max: float, swarms: dict[int, list[dict]], key: str, extra: str = ""
) -> str:
    lines = [
        f'name = "{name}"',
        f'description = "{description}"',
        "dt = 0.1",
        f"t_max = {t_max!r}",
        "d0 = 15.0",
        "seed = 0",
        "",
    ]
    lines += [
        "[params]",
        'avoidance = "paper"  # the paper\'s method, as in the paper; omit for the default',
        "",
    ]
    if extra:
        lines += [extra, ""]
    for s in sorted(swarms):
        uavs = swarms[s]
        lines += [
            "[[swarm]]",
            f'label = "{LABELS[s]}"',
            'uav_type = "fixed_wing"',
            f"target = {_vec(uavs[0]['end'])}",
            "",
        ]
        for u in uavs:
            pos = u.get(key, u["pos"])
            lines += [
                "[[swarm.uav]]",
                f'id = "{u["id"]}"',
                f"position = {_vec(pos)}",
                f"velocity = {_vec(u['vel'])}",
                "",
            ]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    root = Path(__file__).resolve().parents[1]
    src = Path(argv[0]) if argv else root / "docs/spec/paper-scenarios.toml"
    out = Path(argv[1]) if len(argv) > 1 else root / "scenarios"
    data = tomllib.loads(src.read_text())
    out.mkdir(parents=True, exist_ok=True)
    for sc in data["scenario"]:
        swarms: dict[int, list[dict]] = {}
        for u in sc["uav"]:
            swarms.setdefault(u["swarm"], []).append({**u, "id": f"uav{u['id']}"})
        n = sc["id"]
        desc = (
            f"{sc['name']} ({sc['table']}); paper minimum inter-swarm distance {sc['paper_min_distance']} m"
        )
        (out / f"paper-{n}.toml").write_text(
            _scenario(f"paper-{n}-{SLUGS[n]}", desc + "; UAV5 at z = -6 (defect S1)", 250.0, swarms, "pos")
        )
        if any("pos_as_printed" in u for u in sc["uav"]):
            (out / f"paper-{n}-printed.toml").write_text(
                _scenario(
                    f"paper-{n}-{SLUGS[n]}-printed",
                    desc + "; UAV5 at z = +6 as printed",
                    250.0,
                    swarms,
                    "pos_as_printed",
                )
            )
    for test in data["test"]:
        swarms = {}
        for k, u in enumerate(test["uav"]):
            swarms.setdefault(u["swarm"], []).append({**u, "id": f"{LABELS[u['swarm']].lower()}{k + 1}"})
        tid = test["id"].lower()
        accept = test.get("accept", "min_inter_swarm_distance >= d0")
        # t_run is the acceptance window; goal_radius stays the default
        (out / f"{tid}.toml").write_text(
            _scenario(
                f"{tid}",
                f"{test['name']}; synthetic test {test['id']}, accept: {accept} over {test['t_run']} s",
                float(test["t_run"]),
                swarms,
                "pos",
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
