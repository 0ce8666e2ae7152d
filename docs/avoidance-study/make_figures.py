"""Figures and failure diagnostics of the avoidance study (docs/avoidance-study/README.md).

    PYTHONPATH=. nice -n 10 .venv/bin/python docs/avoidance-study/make_figures.py \\
        --battery runs/battery-s0 --paper runs/battery-s0-paper.json [--proto runs/battery-s0-proto.json]

Reads the `battery-run --json` results, re-runs the worst encounters with `diagnostics.py` (the
product run, with every decision's inputs recorded) and writes the PNGs and `diagnostics.json`
beside this file. matplotlib (Agg) is imported here only, never from zenswarm/.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from diagnostics import CLASS_NAMES, Record, run_instrumented  # noqa: E402

from zenswarm.scenario import load_scenario  # noqa: E402

D0 = 15.0
COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
plt.rcParams.update({"font.size": 10, "axes.grid": True, "grid.alpha": 0.3})


def mix(types: str) -> str:
    kinds = set(types.split(","))
    return "all fixed-wing" if kinds == {"FW"} else "all quadrotor" if kinds == {"Q"} else "mixed"


# --- battery overview ------------------------------------------------------------------------------


def overview(paper: list[dict[str, Any]], proto: list[dict[str, Any]] | None, out: Path) -> None:
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.6))
    bins = np.arange(0, 31, 1.0)
    dp = [r["min_inter_swarm_distance_m"] for r in paper]
    ax[0].hist(np.clip(dp, 0, 30), bins=bins, color="tab:red", alpha=0.7, label=f"paper rule (n={len(dp)})")
    if proto:
        dq = [r["min_inter_swarm_distance_m"] for r in proto]
        ax[0].hist(
            np.clip(dq, 0, 30), bins=bins, color="tab:green", alpha=0.6, label=f"prototype 'vo' (n={len(dq)})"
        )
    ax[0].axvline(D0, color="k", ls="--", label="d0 = 15 m")
    ax[0].set(
        xlabel="min inter-swarm distance per scene [m] (clipped at 30)",
        ylabel="scenes",
        title="Minimum inter-swarm distance",
    )
    ax[0].legend(fontsize=9)

    counts = sorted({r["swarms"] for r in paper})
    width = 0.38
    for k, (rows, name, color) in enumerate([(paper, "paper", "tab:red"), (proto, "prototype", "tab:green")]):
        if not rows:
            continue
        rate = [
            100 * np.mean([not r["passed"] for r in rows if r["swarms"] == c])
            if any(r["swarms"] == c for r in rows)
            else 0
            for c in counts
        ]
        n = [sum(r["swarms"] == c for r in rows) for c in counts]
        x = np.arange(len(counts)) + (k - 0.5) * width
        bars = ax[1].bar(x, rate, width, color=color, alpha=0.75, label=name)
        for b, nn in zip(bars, n, strict=True):
            ax[1].text(b.get_x() + b.get_width() / 2, b.get_height() + 1, f"n={nn}", ha="center", fontsize=8)
    ax[1].set_xticks(np.arange(len(counts)), [str(c) for c in counts])
    ax[1].set(
        xlabel="swarms in the encounter",
        ylabel="failed scenes [%]",
        ylim=(0, 110),
        title="Failure rate by swarm count",
    )
    ax[1].legend(fontsize=9)

    markers = {"all fixed-wing": "o", "all quadrotor": "s", "mixed": "^"}
    for m, mk in markers.items():
        sel = [r for r in paper if mix(r["types"]) == m]
        ax[2].scatter(
            [r["uavs"] for r in sel],
            [r["min_inter_swarm_distance_m"] for r in sel],
            marker=mk,
            s=18,
            alpha=0.7,
            label=f"{m} (n={len(sel)})",
        )
    ax[2].axhline(D0, color="k", ls="--")
    ax[2].set(
        xlabel="UAVs in the encounter",
        ylabel="min inter-swarm distance [m]",
        title="Paper rule: min distance vs encounter size",
        ylim=(0, 40),
    )
    ax[2].legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


# --- one encounter -----------------------------------------------------------------------------------


def inter_distance(rec: Record) -> tuple[np.ndarray, tuple[int, int, int]]:
    """(T, N, N) inter-swarm distance (inf for same swarm / gone) and the (t, i, j) of its minimum."""
    pos = rec.pos
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=3)
    other = rec.swarm[:, None] != rec.swarm[None, :]
    d = np.where(other[None] & ~np.isnan(d), d, np.inf)
    k, i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return d, (int(k), int(i), int(j))


def tracks_figure(rec: Record, scene: str, title: str, out: Path) -> None:
    d, (k, i, j) = inter_distance(rec)
    fig = plt.figure(figsize=(17, 5.6))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax2 = fig.add_subplot(1, 3, 2)
    axd = fig.add_subplot(1, 3, 3)
    for u in range(len(rec.ids)):
        c = COLORS[rec.swarm[u] % len(COLORS)]
        p = rec.pos[:, u]
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=c, lw=0.7)
        ax2.plot(p[:, 0], p[:, 1], color=c, lw=0.7)
        ax2.plot(p[0, 0], p[0, 1], "o", color=c, ms=3)
    for s, label in enumerate(rec.labels):
        kind = "FW" if rec.fixed_wing[rec.swarm == s][0] else "Q"
        ax2.plot(
            [],
            [],
            color=COLORS[s % len(COLORS)],
            label=f"swarm {label} ({kind}, {np.sum(rec.swarm == s)} UAVs)",
        )
    for ax in (ax3, ax2):
        ax.plot(*rec.pos[k, [i, j], :2].T, "k-", lw=2) if ax is ax2 else None
    ax3.scatter(*rec.pos[k, [i, j]].T, color="k", s=40, depthshade=False)
    ax2.scatter(
        *rec.pos[k, [i, j], :2].T,
        color="k",
        s=40,
        zorder=5,
        label=f"closest pass {d[k, i, j]:.1f} m ({rec.ids[i]}–{rec.ids[j]}, t={rec.t[k]:.1f} s)",
    )
    ax3.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="3D tracks")
    ax2.set(xlabel="x [m]", ylabel="y [m]", title="top view (dots: start)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.legend(fontsize=8, loc="best")
    # inset-like zoom handled by the third panel: pairwise swarm distances over time
    labels = rec.labels
    for a in range(len(labels)):
        for b in range(a + 1, len(labels)):
            ia, ib = np.flatnonzero(rec.swarm == a), np.flatnonzero(rec.swarm == b)
            dab = d[:, ia][:, :, ib].reshape(len(rec.t), -1).min(axis=1)
            dab = np.where(np.isfinite(dab), dab, np.nan)
            if np.nanmin(dab) < 60:
                axd.plot(rec.t, dab, lw=1.2, label=f"{labels[a]}–{labels[b]} (min {np.nanmin(dab):.1f} m)")
    axd.axhline(D0, color="k", ls="--", label="d0")
    axd.set(
        xlabel="t [s]",
        ylabel="min distance between the two swarms [m]",
        ylim=(0, 80),
        xlim=(rec.t[k] - 40, rec.t[k] + 30),
        title="inter-swarm distance per swarm pair (pairs < 60 m)",
    )
    axd.legend(fontsize=8, ncol=2)
    fig.suptitle(f"{scene}: {title}", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=105)
    plt.close(fig)


def pair_series(rec: Record, i: int, j: int) -> dict[str, np.ndarray]:
    """CPA quantities of the ordered pair (i, j) from the recorded states, every step."""
    rel = rec.pos[:, j] - rec.pos[:, i]
    vr = rec.vel[:, j] - rec.vel[:, i]
    vv = np.einsum("ij,ij->i", vr, vr)
    tau = -np.einsum("ij,ij->i", rel, vr) / np.maximum(vv, 1e-12)
    miss = rel + vr * tau[:, None]
    return {"r": np.linalg.norm(rel, axis=1), "tau": tau, "d_cpa": np.linalg.norm(miss, axis=1)}


def latch_series(rec: Record, i: int, j: int) -> np.ndarray:
    """Latch (i→j) per step k (the decision that produced state k), False where not logged."""
    out = np.zeros(len(rec.t), dtype=bool)
    log = rec.pair_log.get((i, j))
    if log:
        ks = np.round(np.array(log["t"]) / (rec.t[1] - rec.t[0])).astype(int)
        out[ks[ks < len(out)]] = np.array(log["latched"])[ks < len(out)]
    return out


def why_figure(rec: Record, scene: str, i: int, j: int, out: Path, theta_max: float) -> None:
    d, (k, _, _) = inter_distance(rec)
    t = rec.t
    win = (t >= t[k] - 30) & (t <= t[k] + 5)
    ps = pair_series(rec, i, j)
    li, lj = latch_series(rec, i, j), latch_series(rec, j, i)
    fig, ax = plt.subplots(5, 1, figsize=(12, 13.5), sharex=True)
    ax[0].plot(t[win], ps["r"][win], "k", label=f"distance {rec.ids[i]}–{rec.ids[j]}")
    dc = np.where((ps["tau"] > 0) & (ps["r"] < 150), ps["d_cpa"], np.nan)
    ax[0].plot(t[win], dc[win], color="tab:blue", label="predicted miss d_CPA (τ>0, r<150 m)")
    ax[0].axhline(D0, color="r", ls="--", label="d0")
    ax[0].axhline(D0 + 0.5, color="tab:orange", ls=":", label="activation d0 + m_on")
    on = (li | lj) & win
    ax[0].fill_between(t, 0, 60, where=on, color="tab:green", alpha=0.15, label="CPA force on for this pair")
    ax[0].set(
        ylim=(0, 60),
        ylabel="[m]",
        title=f"{scene}: worst pair {rec.ids[i]} (swarm {rec.labels[rec.swarm[i]]}) – "
        f"{rec.ids[j]} (swarm {rec.labels[rec.swarm[j]]}), min {d[k, i, j]:.1f} m at t = {t[k]:.1f} s",
    )
    ax[0].legend(fontsize=8, loc="upper right")
    for u, c in ((i, "tab:purple"), (j, "tab:cyan")):
        name = f"{rec.ids[u]} ({'FW' if rec.fixed_wing[u] else 'Q'})"
        ax[1].step(t[win], rec.threats[win, u], color=c, where="post", label=name)
        coh = np.where(
            rec.push_abs[:, u] > 0,
            np.linalg.norm(rec.push[:, u], axis=1) / np.maximum(rec.push_abs[:, u], 1e-12),
            np.nan,
        )
        ax[2].plot(t[win], coh[win], color=c, label=name)
        ax[3].plot(t[win], rec.turn[win, u] / theta_max, color=c, label=f"{name}: actual turn")
        ax[3].plot(
            t[win],
            np.minimum(rec.des_turn[win, u], 0.6) / theta_max,
            color=c,
            ls=":",
            lw=0.8,
            label=f"{name}: requested turn (clipped)",
        )
        pz = np.abs(rec.push[:, u, 2]) / np.maximum(np.linalg.norm(rec.push[:, u], axis=1), 1e-12)
        ax[4].plot(
            t[win],
            np.where(rec.threats[:, u] > 0, pz, np.nan)[win],
            color=c,
            label=f"{name}: |push_z|/|push|",
        )
        ax[4].plot(
            t[win],
            np.linalg.norm(rec.vel[win, u], axis=1) / 5.0,
            color=c,
            ls="--",
            lw=0.8,
            label=f"{name}: speed / v0",
        )
    ax[1].set(ylabel="|O_i| (CPA threats)", title="number of simultaneous CPA threats")
    ax[2].set(
        ylabel="|Σ pushes| / Σ |pushes|",
        ylim=(-0.05, 1.05),
        title="coherence of the pairwise CPA pushes (1 = agree, 0 = cancel)",
    )
    ax[3].axhline(1.0, color="r", ls="--", lw=0.8)
    ax[3].set(
        ylabel="turn / θ_max",
        ylim=(0, 12.5),
        title="turn per step (1 = saturated at θ_max) and the turn the rule asked for",
    )
    ax[4].set(
        ylabel="fraction", ylim=(-0.05, 1.15), xlabel="t [s]", title="vertical share of the net push; speed"
    )
    for a in ax[1:]:
        a.legend(fontsize=8, loc="upper left")
    for a in ax:
        a.axvline(t[k], color="r", lw=0.8)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


# --- per-case mechanism numbers -------------------------------------------------------------------


def analyse_scene(args: tuple[str, str, str]) -> dict[str, Any]:
    """Instrumented re-run of one scene; numbers describing its closest inter-swarm pass."""
    path, id_i, id_j = args
    sc = load_scenario(path)
    i, j = sc.ids.index(id_i), sc.ids.index(id_j)
    rec = run_instrumented(sc, pairs=[(i, j), (j, i)])
    return case_numbers(rec, i, j, sc.params.theta_max) | {"scene": Path(path).stem}


def case_numbers(rec: Record, i: int, j: int, theta_max: float) -> dict[str, Any]:
    ps = pair_series(rec, i, j)
    k = int(np.nanargmin(np.where(np.isnan(ps["r"]), np.inf, ps["r"])))
    dt = rec.t[1] - rec.t[0]
    lat = latch_series(rec, i, j) | latch_series(rec, j, i)
    # the latch episode that ends at (or just before) the minimum
    start = k
    while start > 0 and lat[start]:
        start -= 1
    latched_at_min = bool(lat[max(k - 5, 0) : k + 1].any())
    first = start + 1 if latched_at_min else None
    w10 = slice(max(k - int(10 / dt), 0), k + 1)
    w5 = slice(max(k - int(5 / dt), 0), k + 1)
    sat = lambda u: float(np.mean(rec.turn[w5, u] >= 0.99 * theta_max))  # noqa: E731

    def coherence(u: int) -> float:
        m = rec.push_abs[w10, u] > 0
        if not m.any():
            return float("nan")
        return float(np.mean(np.linalg.norm(rec.push[w10, u][m], axis=1) / rec.push_abs[w10, u][m]))

    k10 = max(k - int(10 / dt), 0)
    k_on = first if first is not None else k
    cls_log = rec.pair_log.get((i, j))
    cls = None
    if cls_log and first is not None:
        ks = np.round(np.array(cls_log["t"]) / dt).astype(int)
        hit = np.flatnonzero(ks == first)
        cls = CLASS_NAMES[cls_log["cls"][hit[0]]] if len(hit) else None
    return {
        "pair": [rec.ids[i], rec.ids[j]],
        "types": ["FW" if rec.fixed_wing[u] else "Q" for u in (i, j)],
        "min_m": float(ps["r"][k]),
        "t_min": float(rec.t[k]),
        "latched_at_min": latched_at_min,
        "warning_s": float((k - first) * dt) if first is not None else 0.0,
        "r_at_latch_m": float(ps["r"][k_on]),
        "tau_at_latch_s": float(ps["tau"][k_on]),
        "d_cpa_10s_before_m": float(ps["d_cpa"][k10]) if ps["tau"][k10] > 0 else float("nan"),
        "max_threats_10s": int(max(rec.threats[w10, i].max(), rec.threats[w10, j].max())),
        "coherence_10s": float(np.nanmin([coherence(i), coherence(j)])),
        "saturation_5s": max(sat(i), sat(j)),
        "class_at_latch": cls,
        "min_speed_5s": float(min(np.nanmin(np.linalg.norm(rec.vel[w5, u], axis=1)) for u in (i, j))),
    }


def mechanisms_figure(cases: list[dict[str, Any]], controls: list[dict[str, Any]], out: Path) -> None:
    fig, ax = plt.subplots(2, 3, figsize=(16, 8.5))
    ax = ax.ravel()
    spec = [
        ("warning_s", "warning time: CPA force on before the closest pass [s]", np.arange(0, 31, 1.5)),
        ("d_cpa_10s_before_m", "predicted miss d_CPA 10 s before the closest pass [m]", np.arange(0, 61, 3)),
        ("max_threats_10s", "max simultaneous CPA threats |O| (pair, last 10 s)", np.arange(-0.5, 16.5, 1)),
        ("coherence_10s", "coherence of the pushes (last 10 s, lower UAV)", np.linspace(0, 1, 21)),
        ("saturation_5s", "fraction of the last 5 s turning at θ_max", np.linspace(0, 1, 21)),
        ("min_m", "closest pass [m]", np.arange(0, 31, 1.5)),
    ]
    for a, (key, label, bins) in zip(ax, spec, strict=True):
        for rows, name, color in (
            (cases, "failing scenes", "tab:red"),
            (controls, "passing scenes", "tab:green"),
        ):
            vals = np.array([r[key] for r in rows], dtype=float)
            vals = vals[np.isfinite(vals)]
            if len(vals):
                a.hist(
                    np.clip(vals, bins[0], bins[-1]),
                    bins=bins,
                    alpha=0.55,
                    color=color,
                    label=f"{name} (n={len(vals)}, median {np.median(vals):.2f})",
                )
        a.set(xlabel=label, ylabel="scenes")
        a.legend(fontsize=8)
    fig.suptitle(
        "Closest inter-swarm pass of each scene: paper rule, failing vs passing encounters", fontsize=11
    )
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--battery", type=Path, required=True)
    ap.add_argument("--paper", type=Path, required=True)
    ap.add_argument("--proto", type=Path)
    ap.add_argument("--worst", type=int, default=3)
    ap.add_argument("--cases", type=int, default=40, help="failing scenes to analyse (worst first)")
    ap.add_argument("--controls", type=int, default=20, help="passing scenes to analyse (closest first)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-cases", action="store_true")
    ap.add_argument("--from-jsonl", action="store_true", help="plot the cases already in cases.jsonl")
    ap.add_argument(
        "--proto-tracks", nargs="*", default=[], help="scenes to plot flown with the prototype rule"
    )
    a = ap.parse_args()
    paper = json.loads(a.paper.read_text())["scenes"]
    proto = json.loads(a.proto.read_text())["scenes"] if a.proto else None
    if proto:
        names = {r["scene"] for r in proto}
        paper_sub = [r for r in paper if r["scene"] in names]
        print(f"prototype covers {len(names)} scenes")
    else:
        paper_sub = paper
    overview(paper, proto, HERE / "overview.png")
    del paper_sub
    ranked = sorted(paper, key=lambda r: r["min_inter_swarm_distance_m"])
    for n, row in enumerate(ranked[: a.worst], start=1):
        sc = load_scenario(a.battery / f"{row['scene']}.toml")
        i, j = (sc.ids.index(x) for x in row["min_inter_swarm_pair"])
        rec = run_instrumented(sc, pairs=[(i, j), (j, i)])
        title = (
            f"{row['swarms']} swarms, {row['uavs']} UAVs ({row['types']}); paper rule: min inter-swarm "
            f"distance {row['min_inter_swarm_distance_m']:.2f} m, {row['violating_pairs']} violating pairs"
        )
        tracks_figure(rec, row["scene"], title, HERE / f"worst{n}-tracks.png")
        why_figure(rec, row["scene"], i, j, HERE / f"worst{n}-why.png", sc.params.theta_max)
        print(f"worst {n}: {row['scene']}", json.dumps(case_numbers(rec, i, j, sc.params.theta_max)))
    for n, scene in enumerate(a.proto_tracks, start=1):
        from prototype import decide_vo

        sc = load_scenario(a.battery / f"{scene}.toml")
        rec = run_instrumented(sc, decide_fn=decide_vo)
        d, (k, i, j) = inter_distance(rec)
        row = next(r for r in paper if r["scene"] == scene)
        title = (
            f"PROTOTYPE rule 'vo': min inter-swarm distance {d[k, i, j]:.2f} m "
            f"(paper rule: {row['min_inter_swarm_distance_m']:.2f} m)"
        )
        tracks_figure(rec, scene, title, HERE / f"proto-worst{n}-tracks.png")
        same = rec.swarm[:, None] == rec.swarm[None, :]
        late = rec.t >= 20.0
        dd = np.linalg.norm(rec.pos[late][:, :, None] - rec.pos[late][:, None], axis=3)
        dd = np.where(same[None] & ~np.eye(len(rec.ids), dtype=bool)[None] & ~np.isnan(dd), dd, np.inf)
        speed = np.linalg.norm(rec.vel, axis=2)
        pitch = np.arcsin(np.clip(rec.vel[..., 2] / np.maximum(speed, 1e-12), -1, 1))
        fw = rec.fixed_wing
        print(
            f"proto {scene}: inter-swarm min {d[k, i, j]:.2f} m; intra-swarm min (t>=20 s) {dd.min():.2f} m; "
            f"max turn {np.nanmax(rec.turn):.4f} rad/step; max |pitch| {np.nanmax(np.abs(pitch)):.3f} rad; "
            f"fixed-wing max ||v|-v0| {np.nanmax(np.abs(speed[:, fw] - 5.0)) if fw.any() else 0:.2e}; "
            f"min quadrotor speed {np.nanmin(speed[:, ~fw]) if (~fw).any() else float('nan'):.2f} m/s; "
            f"arrived {rec.arrival}"
        )
    if a.skip_cases:
        return 0
    failing = [r for r in ranked if not r["passed"] and r["min_inter_swarm_distance_m"] < D0][: a.cases]
    passing = [r for r in ranked if r["passed"]][: a.controls]
    # interleave failing and passing scenes and keep every result as it arrives (cases.jsonl), so a
    # partial run is usable; --from-jsonl re-plots from that file without re-running
    order = [("failing", r) for r in failing]
    for n, r in enumerate(passing):
        order.insert(min(len(order), 2 * n + 1 + n), ("passing", r))
    cache = HERE / "cases.jsonl"
    done = {}
    if cache.exists():
        for line in cache.read_text().splitlines():
            row = json.loads(line)
            done[row["scene"]] = row
    todo = [(kind, r) for kind, r in order if r["scene"] not in done and not a.from_jsonl]
    jobs = [(str(a.battery / f"{r['scene']}.toml"), *r["min_inter_swarm_pair"]) for _, r in todo]
    if jobs:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(a.workers, mp_context=ctx) as pool, cache.open("a") as fh:
            for (kind, _), res in zip(todo, pool.map(analyse_scene, jobs), strict=True):
                res["kind"] = kind
                fh.write(json.dumps(res) + "\n")
                fh.flush()
                done[res["scene"]] = res
    cases = [done[r["scene"]] for r in failing if r["scene"] in done]
    controls = [done[r["scene"]] for r in passing if r["scene"] in done]
    mechanisms_figure(cases, controls, HERE / "mechanisms.png")
    (HERE / "diagnostics.json").write_text(
        json.dumps({"failing": cases, "passing": controls}, indent=1) + "\n"
    )
    for name, rows in (("failing", cases), ("passing", controls)):
        print(name, len(rows))
        for key in (
            "latched_at_min",
            "warning_s",
            "d_cpa_10s_before_m",
            "max_threats_10s",
            "coherence_10s",
            "saturation_5s",
            "min_speed_5s",
            "tau_at_latch_s",
            "r_at_latch_m",
        ):
            vals = np.array([float(r[key]) for r in rows])
            print(f"  {key:22s} median {np.nanmedian(vals):7.2f}  mean {np.nanmean(vals):7.2f}")
        from collections import Counter

        print("  class at latch", Counter(r["class_at_latch"] for r in rows))
        print("  types", Counter(tuple(sorted(r["types"])) for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
