"""The paper's two figures per run: 3D trajectories and pairwise distances over time; and, for a
realtime run, how it kept up (`plot_realtime`).

Imports matplotlib at module level (Agg backend, no windows); apart from it only
`analysis.convergence` uses matplotlib, and imports it on call. Functions return a `Figure` and
save it when given a path. Units: m, s; world frame (z up).
"""

from __future__ import annotations

import io
from itertools import combinations
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from zenswarm.analysis.fitness import I64, active_mask
from zenswarm.analysis.metrics import PairDistances, all_pairs, pair_distances, pair_minima
from zenswarm.analysis.realtime import COAST_CEILING, RATE_FLOOR, STALE_CEILING, RealtimeSeries
from zenswarm.trajectory import Trajectory

SWARM_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
PAIR_COLOURS = ("#ff7f0e", "#9467bd", "#17becf", "#2ca02c", "#8c564b", "#e377c2", "#bcbd22", "#1f77b4")
MAX_PAIRS = 400
"""At most this many pair curves are drawn (the closest ones) in the distance figure."""
DPI = 150


def _swarm_colour(labels: list[str]) -> dict[str, str]:
    return {lab: SWARM_COLOURS[n % len(SWARM_COLOURS)] for n, lab in enumerate(sorted(set(labels)))}


def _last_present(present: np.ndarray[Any, np.dtype[np.bool_]]) -> I64:
    return np.asarray(present.shape[0] - 1 - np.argmax(present[::-1], axis=0), dtype=np.int64)


def _closest_inter(traj: Trajectory) -> tuple[int, int, int, float] | None:
    """(sample, i, j, distance) of the closest inter-swarm approach, or None with one swarm."""
    i, j, dmin = pair_minima(traj)
    inter = np.array([traj.swarm[a] != traj.swarm[b] for a, b in zip(i, j, strict=True)], dtype=np.bool_)
    if not inter.any() or not np.isfinite(dmin[inter]).any():
        return None
    k = int(np.flatnonzero(inter)[np.argmin(dmin[inter])])
    a, b = int(i[k]), int(j[k])
    d = np.linalg.norm(traj.position[:, a] - traj.position[:, b], axis=-1)
    n = int(np.nanargmin(d))
    return n, a, b, float(d[n])


def _save(fig: Figure, path: Path | None) -> None:
    if path is not None:
        fig.savefig(path, dpi=DPI)


def figure_png(fig: Figure) -> bytes:
    """The figure rendered as PNG bytes (for atomic writes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def close(fig: Figure) -> None:
    """Release a figure's memory (pyplot keeps a reference otherwise)."""
    plt.close(fig)


# ---------------------------------------------------------------------------------------------------
# (a) trajectories


def plot_trajectories(traj: Trajectory, path: Path | None = None) -> Figure:
    """3D paths coloured by swarm (○ start, □ end, ★ swarm target) with a top view (x–y)
    and the altitude over time (z–t, which shows vertical manoeuvres whatever the heading).

    The closest inter-swarm approach is drawn as a black segment between the two UAVs. The 3D box
    exaggerates the thin axes (at least 30 % of the longest side) so manoeuvres of a few metres show;
    the 2D views use independent axis scales for the same reason.
    """
    pos = traj.position
    present = active_mask(traj.position, traj.velocity)
    colour = _swarm_colour(traj.swarm)
    fig = plt.figure(figsize=(15, 7.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1), wspace=0.08)
    ax3: Any = fig.add_subplot(grid[:, 0], projection="3d")
    top: Axes = fig.add_subplot(grid[0, 1])
    side: Axes = fig.add_subplot(grid[1, 1])
    last = _last_present(present)
    for n in range(len(traj.ids)):
        if not present[:, n].any():
            continue
        c = colour[traj.swarm[n]]
        x, y, z = pos[:, n, 0], pos[:, n, 1], pos[:, n, 2]
        first = int(np.argmax(present[:, n]))
        end = int(last[n])
        ax3.plot(x, y, z, color=c, lw=1.2)
        ax3.scatter(
            *pos[first, n], color=c, marker="o", s=30, edgecolors="k", linewidths=0.5, depthshade=False
        )
        ax3.scatter(*pos[end, n], color=c, marker="s", s=30, edgecolors="k", linewidths=0.5, depthshade=False)
        for ax, (a, b) in ((top, (x, y)), (side, (traj.t, z))):
            ax.plot(a, b, color=c, lw=1.0)
            ax.plot(a[first], b[first], "o", color=c, mec="k", mew=0.5, ms=5)
            ax.plot(a[end], b[end], "s", color=c, mec="k", mew=0.5, ms=5)
    for lab in sorted(set(traj.swarm)):
        members = [n for n, s in enumerate(traj.swarm) if s == lab]
        g = traj.target[members[0]]
        ax3.scatter(
            *g, color=colour[lab], marker="*", s=220, edgecolors="k", linewidths=0.7, depthshade=False
        )
        top.plot(g[0], g[1], "*", color=colour[lab], mec="k", mew=0.7, ms=14)
        ax3.text(g[0], g[1], g[2] + 3, f"  target {lab}", fontsize=8)

    closest = _closest_inter(traj)
    if closest is not None:
        k_c, i_c, j_c, d = closest
        seg = pos[k_c][[i_c, j_c]]
        ax3.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="k", lw=2.0)
        top.plot(seg[:, 0], seg[:, 1], color="k", lw=2.0)
        t_c = float(traj.t[k_c])
        side.plot([t_c, t_c], seg[:, 2], color="k", lw=2.0)
        side.axvline(t_c, color="k", ls=":", lw=0.8)
        note = f"closest: {traj.ids[i_c]}–{traj.ids[j_c]} {d:.2f} m at {traj.t[k_c]:.1f} s"
        for ax, k in ((top, 1), (side, 2)):
            xy = (float(seg[:, 0].mean()) if k == 1 else t_c, float(seg[:, k].mean()))
            y_lo, y_hi = ax.get_ylim()
            x_lo, x_hi = ax.get_xlim()
            up = xy[1] < 0.5 * (y_lo + y_hi)
            right = xy[0] < 0.6 * x_lo + 0.4 * x_hi
            ax.annotate(
                note,
                xy=xy,
                xytext=(20 if right else -20, 22 if up else -22),
                ha="left" if right else "right",
                va="bottom" if up else "top",
                textcoords="offset points",
                fontsize=8,
                arrowprops={"arrowstyle": "-", "color": "k", "lw": 0.6},
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.6", "alpha": 0.9},
            )

    finite = pos[present]
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    lo, hi = np.minimum(lo, traj.target.min(axis=0)), np.maximum(hi, traj.target.max(axis=0))
    span = np.maximum(hi - lo, 1.0)
    ax3.set_box_aspect(tuple(np.maximum(span, 0.3 * span.max()) / span.max()), zoom=1.1)
    ax3.set_xlabel("x (m)", labelpad=10)
    ax3.set_ylabel("y (m)", labelpad=10)
    ax3.set_zlabel("z (m)", labelpad=0)
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax3.view_init(elev=22, azim=-60)
    ax3.set_title("3D trajectories (thin axes exaggerated)", fontsize=10)
    top.set_title("top view", fontsize=10)
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    side.set_title("altitude over time", fontsize=10)
    side.set_xlabel("t (s)")
    pad = 0.015 * float(traj.t[-1] - traj.t[0])
    side.set_xlim(traj.t[0] - pad, traj.t[-1] + pad)
    side.set_ylabel("z (m)")
    for ax in (top, side):
        ax.grid(True, lw=0.4, alpha=0.5)
    handles = [Line2D([], [], color=colour[lab], lw=2, label=f"swarm {lab}") for lab in sorted(colour)]
    handles += [
        Line2D([], [], ls="", marker="o", mfc="w", mec="k", label="start"),
        Line2D([], [], ls="", marker="s", mfc="w", mec="k", label="end"),
        Line2D([], [], ls="", marker="*", mfc="w", mec="k", ms=12, label="target"),
    ]
    if closest is not None:
        handles.append(Line2D([], [], color="k", lw=2, label="closest inter-swarm approach"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9, frameon=False)
    fig.suptitle(f"{traj.scenario}: trajectories ({len(traj.ids)} UAVs, engine {traj.engine})", fontsize=13)
    _save(fig, path)
    return fig


# ---------------------------------------------------------------------------------------------------
# (b) distances


def _select_pairs(traj: Trajectory, max_pairs: int) -> tuple[I64, I64]:
    n = len(traj.ids)
    if n * (n - 1) // 2 <= max_pairs:
        return all_pairs(n)
    i, j, dmin = pair_minima(traj)
    keep = np.sort(np.argsort(dmin, kind="stable")[:max_pairs])
    return i[keep], j[keep]


def _pair_style(pd: PairDistances) -> tuple[dict[tuple[str, str], str], list[tuple[str, str]]]:
    labels = sorted({lab for pair in pd.labels for lab in pair})
    combos = list(combinations(labels, 2))
    colour = {c: PAIR_COLOURS[n % len(PAIR_COLOURS)] for n, c in enumerate(combos)}
    return colour, combos


def plot_distances(traj: Trajectory, path: Path | None = None, *, max_pairs: int = MAX_PAIRS) -> Figure:
    """Pairwise distances over time: overview (log scale) and a zoom on the closest inter-swarm approach.

    Inter-swarm pairs are coloured by swarm combination, intra-swarm pairs thin grey, the closest
    inter-swarm pair black; the safe distance d0 is dashed. With more than `max_pairs` pairs only the
    `max_pairs` closest are drawn.
    """
    d0 = traj.params.d0
    pd = pair_distances(traj, _select_pairs(traj, max_pairs))
    colour, combos = _pair_style(pd)
    closest = _closest_inter(traj)
    fig, (ax, zoom) = plt.subplots(
        2, 1, figsize=(12, 8.5), layout="constrained", gridspec_kw={"height_ratios": (1.15, 1)}
    )
    t = pd.t
    for k in np.flatnonzero(~pd.inter):
        ax.plot(t, pd.distance[:, k], color="0.55", lw=0.6, alpha=0.7, zorder=1)
        zoom.plot(t, pd.distance[:, k], color="0.55", lw=0.6, alpha=0.7, zorder=1)
    hot = None if closest is None else (closest[1], closest[2])
    for k in np.flatnonzero(pd.inter):
        la, lb = sorted(pd.labels[k])
        is_hot = hot == (int(pd.i[k]), int(pd.j[k]))
        style: dict[str, Any] = (
            {"color": "k", "lw": 2.2, "zorder": 4}
            if is_hot
            else {"color": colour[(la, lb)], "lw": 1.1, "zorder": 2}
        )
        ax.plot(t, pd.distance[:, k], **style)
        zoom.plot(t, pd.distance[:, k], **style)
    for a in (ax, zoom):
        a.axhline(d0, color="r", ls="--", lw=1.4, zorder=3)
        a.grid(True, which="both", lw=0.4, alpha=0.5)
        a.set_xlabel("t (s)")
        a.set_ylabel("distance (m)")
    finite = pd.distance[np.isfinite(pd.distance)]
    if finite.size:
        ax.set_yscale("log")
        ax.set_ylim(max(0.5, 0.7 * min(float(finite.min()), d0)), 1.3 * float(finite.max()))
    ax.set_xlim(t[0], t[-1])
    ax.set_title("all pairs (log scale)", fontsize=10)

    handles: list[Line2D] = [
        Line2D([], [], color=colour[c], lw=1.5, label=f"inter-swarm {c[0]}–{c[1]}")
        for c in combos
        if any(tuple(sorted(pd.labels[k])) == c for k in np.flatnonzero(pd.inter))
    ]
    if (~pd.inter).any():
        handles.append(Line2D([], [], color="0.55", lw=0.8, label="intra-swarm"))
    handles.append(Line2D([], [], color="r", ls="--", lw=1.4, label=f"safe distance d0 = {d0:g} m"))
    if closest is not None:
        n, a, b, d = closest
        tc = float(traj.t[n])
        label = f"closest inter-swarm: {traj.ids[a]}–{traj.ids[b]}, {d:.2f} m at t = {tc:.1f} s"
        handles.append(Line2D([], [], color="k", lw=2.2, label=label))
        ax.plot(tc, d, "o", mfc="none", mec="k", ms=10, mew=1.5, zorder=5)
        zoom.plot(tc, d, "o", mfc="none", mec="k", ms=10, mew=1.5, zorder=5)
        zoom.annotate(
            f"{d:.2f} m\n{traj.ids[a]}–{traj.ids[b]}\nt = {tc:.1f} s",
            xy=(tc, d),
            xytext=(30, -8),
            textcoords="offset points",
            fontsize=10,
            va="top",
            arrowprops={"arrowstyle": "->", "color": "k"},
            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.5"},
        )
        zoom.set_xlim(tc - 8.0, tc + 8.0)
        zoom.set_ylim(min(d0 - 2.0, d - 1.0), max(d0 + 10.0, d + 5.0))
        zoom.set_title(f"zoom on the closest inter-swarm approach (±8 s around t = {tc:.1f} s)", fontsize=10)
    else:
        zoom.set_ylim(0.0, 4.0 * d0)
        zoom.set_title("no inter-swarm pair: distances below 4·d0", fontsize=10)
    shown = (
        f"{pd.i.size} closest of {len(traj.ids) * (len(traj.ids) - 1) // 2} pairs"
        if pd.i.size < (len(traj.ids) * (len(traj.ids) - 1) // 2)
        else f"{pd.i.size} pairs"
    )
    fig.legend(
        handles=handles, loc="outside lower center", ncol=min(len(handles), 3), fontsize=9, frameon=False
    )
    fig.suptitle(f"{traj.scenario}: pairwise distances ({shown})", fontsize=13)
    _save(fig, path)
    return fig


def plot_realtime(rt: RealtimeSeries, scenario: str, path: Path | None = None) -> Figure:
    """A realtime run over sim time: the share of stale decisions and of coasted UAV-ticks (top)
    and the achieved rate against the requested one (bottom), with the overload thresholds."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
    top.plot(rt.t_share, 100 * rt.stale_share, "o-", ms=3, color="#d62728", label="stale decisions")
    top.plot(rt.t_share, 100 * rt.coasted_share, "s-", ms=3, color="#9467bd", label="coasted UAV-ticks")
    top.axhline(100 * STALE_CEILING, ls="--", color="grey", lw=1, label=f"threshold {STALE_CEILING:.0%}")
    if COAST_CEILING != STALE_CEILING:
        top.axhline(100 * COAST_CEILING, ls=":", color="grey", lw=1)
    top.set_ylabel("share [%]")
    top.set_ylim(bottom=0)
    top.legend(fontsize=9, loc="best")
    top.grid(alpha=0.3)
    if len(rt.rate):  # one step per wall window, over the sim time it covered
        bottom.stairs(
            rt.rate, rt.t_rate, baseline=None, color="#1f77b4", lw=1.5, label="achieved (per wall window)"
        )
    if rt.requested_rate is not None:
        bottom.axhline(rt.requested_rate, ls="--", color="k", lw=1, label=f"requested {rt.requested_rate:g}")
        bottom.axhline(
            RATE_FLOOR * rt.requested_rate, ls=":", color="grey", lw=1, label=f"{RATE_FLOOR:.0%} of requested"
        )
    bottom.set_ylabel("rate [sim s / wall s]")
    bottom.set_xlabel("sim time [s]")
    bottom.set_ylim(bottom=0)
    bottom.legend(fontsize=9, loc="lower right")
    bottom.grid(alpha=0.3)
    verdict = "OVERLOADED" if rt.overloaded else "kept up"
    fig.suptitle(f"{scenario}: realtime run, {verdict}", fontsize=13)
    _save(fig, path)
    return fig


def plot_all(traj: Trajectory) -> dict[str, bytes]:
    """Both figures as PNG bytes: {'trajectories.png': …, 'distances.png': …}."""
    out: dict[str, bytes] = {}
    for name, make in (("trajectories.png", plot_trajectories), ("distances.png", plot_distances)):
        fig = make(traj)
        try:
            out[name] = figure_png(fig)
        finally:
            close(fig)
    return out


__all__ = ["close", "figure_png", "plot_all", "plot_distances", "plot_realtime", "plot_trajectories"]
