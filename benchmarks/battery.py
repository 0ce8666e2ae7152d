"""Both avoidance rules on the generated encounter battery, side by side.

Usage: ``nice -n 10 .venv/bin/python -m benchmarks.battery [--count 250] [--seed 0] [--workers 2]
[--out benchmarks/results/battery.json] [--figures docs/avoidance-study] [--rules paper vo]``

Generates `count` encounters with `zenswarm.battery.generate_battery(count, seed)` (the scenes of
`zenswarm battery --count N --seed S`), flies each with `avoidance = "paper"` and `"vo"` (every other
parameter at its default) through `analysis.battery_run.run_battery`, and reports per rule: pass rate (min
inter-swarm distance ≥ d0 and every swarm arrived), inter-swarm violating pairs (UAV pairs closer than
d0), worst and median minimum distance, median and max path overhead (A4 per UAV, max per scene),
arrivals, the battery-wide A2/A3 numbers (min intra-swarm distance for t ≥ 20 s, max turn per step,
max |pitch|, fixed-wing speed error) and the CPU time; failures by swarm count. The worst encounter
of each rule is re-flown and drawn (3D tracks and pairwise distances, `analysis.plots`) into
`--figures` as `battery-worst-<rule>-tracks.png` / `-distances.png`. Units: m, s, rad.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "battery.json"
DEFAULT_FIGURES = ROOT / "docs" / "avoidance-study"
RULES = ("paper", "vo")

Row = dict[str, Any]


def _worker(path: str, overrides: Any) -> Row:
    """`battery_run.evaluate_scene` plus the battery-wide A2/A3 numbers of one scene."""
    import numpy as np

    from zenswarm.analysis.battery_run import scene_metrics
    from zenswarm.analysis.separation import trajectory_separation
    from zenswarm.engine import simulate
    from zenswarm.scenario import load_scenario

    scenario = load_scenario(path, overrides)
    p = scenario.params
    started = time.process_time()
    traj = simulate(scenario)
    cpu = time.process_time() - started
    sep = trajectory_separation(traj, p.d0)
    row = scene_metrics(traj, p.d0, sep)
    labels = scenario.labels
    kinds = {u.swarm: u.uav_type for u in scenario.uavs}
    dist = row["min_inter_swarm_distance_m"]
    min_intra = sep.intra.distance  # A2: same-swarm spacing after self-organisation (t ≥ 20 s)
    # A3: the hard constraints, checked on the flown velocities (after the initial sample)
    v = traj.velocity
    a, b = v[:-1], v[1:]
    turn = np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))
    speed = np.linalg.norm(v, axis=-1)
    pitch = np.arcsin(np.clip(v[..., 2] / np.where(speed > 0, speed, 1.0), -1.0, 1.0))
    fixed = np.array([t == "fixed_wing" for t in traj.uav_type])
    row.update(
        swarms=len(labels),
        uavs=len(scenario.uavs),
        types=",".join("FW" if kinds[s] == "fixed_wing" else "Q" for s in labels),
        d0=p.d0,
        passed=(dist is None or dist >= p.d0) and row["all_arrived"],
        steps=traj.steps,
        cpu_s=round(cpu, 3),
        min_intra_after_20s_m=round(min_intra, 4) if sep.intra.pair else None,
        max_turn_rad=round(float(np.nanmax(turn)), 6),
        max_abs_pitch_rad=round(float(np.nanmax(np.abs(pitch[1:]))), 6),
        max_fw_speed_error=float(np.nanmax(np.abs(speed[1:, fixed] - p.v0))) if fixed.any() else 0.0,
    )
    return row


def summarise_rule(rows: list[Row]) -> Row:
    """The side-by-side numbers of one rule (see the module docstring)."""
    from zenswarm.analysis.battery_run import summarise

    s = summarise(rows)
    ok = [r for r in rows if "error" not in r]
    overheads = [r["max_path_overhead"] for r in ok]
    intra = [r["min_intra_after_20s_m"] for r in ok if r["min_intra_after_20s_m"] is not None]
    s.update(
        violating_pairs=sum(r["violating_pairs"] for r in ok),
        max_max_path_overhead=max(overheads) if overheads else None,
        min_intra_after_20s_m=min(intra) if intra else None,
        scenes_intra_below_d0=sum(1 for x in intra if x < ok[0]["d0"]) if intra else 0,
        max_turn_rad=max(r["max_turn_rad"] for r in ok) if ok else None,
        max_abs_pitch_rad=max(r["max_abs_pitch_rad"] for r in ok) if ok else None,
        max_fw_speed_error=max(r["max_fw_speed_error"] for r in ok) if ok else None,
        cpu_s=round(sum(r["cpu_s"] for r in ok), 1),
        cpu_per_uav_step_us=round(
            1e6 * sum(r["cpu_s"] for r in ok) / max(sum(r["steps"] * r["uavs"] for r in ok), 1), 2
        ),
    )
    return s


def format_side_by_side(summaries: dict[str, Row]) -> str:
    """A Markdown table of the rules side by side, then failures by swarm count."""
    rules = list(summaries)

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.1f} %"

    def m(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f} m"

    lines_def: list[tuple[str, Callable[[Row], str]]] = [
        ("scenes", lambda s: str(s["scenes"])),
        ("**pass rate**", lambda s: f"**{s['passed']}/{s['scenes']} = {100 * s['pass_rate']:.1f} %**"),
        ("scenes with min inter-swarm distance < d0", lambda s: str(s["scenes_below_d0"])),
        ("violating inter-swarm UAV pairs (< d0)", lambda s: str(s["violating_pairs"])),
        (
            "**worst min inter-swarm distance**",
            lambda s: f"**{m(s['worst_min_distance_m'])}** ({s['worst_scene']})",
        ),
        ("median min inter-swarm distance", lambda s: m(s["median_min_distance_m"])),
        ("scenes where every swarm arrived", lambda s: f"{s['all_arrived']}/{s['scenes']}"),
        ("median path overhead (max over UAVs per scene)", lambda s: pct(s["median_max_path_overhead"])),
        ("max path overhead", lambda s: pct(s["max_max_path_overhead"])),
        (
            "min intra-swarm distance, t ≥ 20 s (scenes < d0)",
            lambda s: f"{m(s['min_intra_after_20s_m'])} ({s['scenes_intra_below_d0']})",
        ),
        (
            "max turn per step / max abs(pitch)",
            lambda s: f"{s['max_turn_rad']:.4f} / {s['max_abs_pitch_rad']:.3f} rad",
        ),
        ("max fixed-wing abs(speed − v0)", lambda s: f"{s['max_fw_speed_error']:.1e} m/s"),
        (
            "CPU time (all scenes) / per UAV-step",
            lambda s: f"{s['cpu_s']:.0f} s / {s['cpu_per_uav_step_us']:.1f} µs",
        ),
        ("errors", lambda s: str(s["errors"])),
    ]
    out = ["| quantity | " + " | ".join(f"`{r}`" for r in rules) + " |", "|---" * (len(rules) + 1) + "|"]
    for name, fn in lines_def:
        out.append(f"| {name} | " + " | ".join(fn(summaries[r]) for r in rules) + " |")
    counts = sorted({k for s in summaries.values() for k in s["by_swarm_count"]}, key=int)
    out += [
        "",
        "| failed / scenes by swarm count | " + " | ".join(counts) + " |",
        "|---" * (len(counts) + 1) + "|",
    ]
    for r in rules:
        by = summaries[r]["by_swarm_count"]
        out.append(
            f"| `{r}` | "
            + " | ".join(f"{by[k]['failed']}/{by[k]['scenes']}" if k in by else "-" for k in counts)
            + " |"
        )
    return "\n".join(out)


def draw_worst(battery_dir: Path, rule: str, scene: str, out_dir: Path) -> list[str]:
    """Re-fly `scene` with `rule` and save its tracks and distances figures; returns the file names."""
    from zenswarm.analysis.plots import close, plot_distances, plot_trajectories
    from zenswarm.engine import simulate
    from zenswarm.scenario import load_scenario

    sc = load_scenario(battery_dir / f"{scene}.toml")
    sc = sc.with_params(sc.params.with_overrides({"avoidance": rule}, source=rule))
    traj = simulate(sc)
    names = []
    for kind, make in (("tracks", plot_trajectories), ("distances", plot_distances)):
        name = f"battery-worst-{rule}-{kind}.png"
        fig = make(traj)
        fig.suptitle(f'avoidance = "{rule}": {fig.get_suptitle()}', fontsize=12)
        fig.savefig(out_dir / name, dpi=150)
        close(fig)
        names.append(name)
    return names


def _write(
    out: Path, count: int, seed: int, results: dict[str, Any], figures: dict[str, list[str]], table: str
) -> None:
    doc = {
        "battery": {"count": count, "seed": seed, "generator": "zenswarm.battery.generate_battery"},
        "pass_criterion": "min inter-swarm distance >= d0 and every swarm arrived before t_max",
        "table_md": table,
        "figures": figures,
        "rules": results,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    from zenswarm.analysis.battery_run import run_battery
    from zenswarm.battery import generate_battery, write_battery
    from zenswarm.params import Params, load_params, params_toml

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=250, help="scenes (default 250)")
    ap.add_argument("--seed", type=int, default=0, help="battery seed (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--rules", nargs="+", default=list(RULES), choices=RULES)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON (default {DEFAULT_OUT})")
    ap.add_argument("--figures", type=Path, default=DEFAULT_FIGURES, help="folder of the worst-case PNGs")
    ap.add_argument("--no-figures", action="store_true")
    a = ap.parse_args(argv)

    previous: dict[str, Any] = {}
    if a.out.exists():  # results of other rules for the same battery are kept (run rules one by one)
        old = json.loads(a.out.read_text(encoding="utf-8"))
        if old.get("battery", {}).get("count") == a.count and old["battery"].get("seed") == a.seed:
            previous = old.get("rules", {})
    with tempfile.TemporaryDirectory(prefix="zenswarm-battery-") as tmp:
        tmp_dir = Path(tmp)
        scenes_dir = tmp_dir / "scenes"
        paths = write_battery(generate_battery(a.count, a.seed), scenes_dir)
        print(f"battery: {len(paths)} scenes, seed {a.seed}; rules {', '.join(a.rules)}; {a.workers} workers")
        results: dict[str, Any] = {r: v for r, v in previous.items() if r not in a.rules}
        for rule in a.rules:
            params = tmp_dir / f"{rule}.toml"
            params.write_text(params_toml(Params(avoidance=rule), [f"rule {rule}"]), encoding="utf-8")
            started = time.monotonic()
            done = [0]

            def progress(row: Row, rule: str = rule, done: list[int] = done) -> None:
                done[0] += 1
                if done[0] % 25 == 0 or done[0] == len(paths):
                    print(f"  [{rule}] {done[0]}/{len(paths)}", file=sys.stderr, flush=True)

            rows = run_battery(paths, load_params(params), a.workers, worker=_worker, on_done=progress)
            wall = time.monotonic() - started
            summary = summarise_rule(rows)
            summary["wall_s"] = round(wall, 1)
            results[rule] = {"summary": summary, "scenes": rows}
            print(f"  [{rule}] {summary['passed']}/{summary['scenes']} passed in {wall:.0f} s", flush=True)
            _write(a.out, a.count, a.seed, results, {}, "")  # keep what is done if a later rule is stopped
        rules = [r for r in RULES if r in results]
        summaries: dict[str, Row] = {r: results[r]["summary"] for r in rules}
        table = format_side_by_side(summaries)
        print()
        print(table)
        figures: dict[str, list[str]] = {}
        if not a.no_figures:
            a.figures.mkdir(parents=True, exist_ok=True)
            for rule in rules:
                worst = summaries[rule]["worst_scene"]
                if worst is not None:
                    figures[rule] = draw_worst(scenes_dir, rule, worst, a.figures)
                    print(f"worst encounter with {rule}: {worst} -> {', '.join(figures[rule])}")
    _write(a.out, a.count, a.seed, results, figures, table)
    print(f"wrote {a.out}")
    return 0 if all(s["errors"] == 0 for s in summaries.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
