"""The paper's two figures per run: 3D trajectories and pairwise distances over time; the per-UAV
time series (`plot_timeseries`); an animation of the top view (`animate`); and, for a realtime
run, how it kept up (`plot_realtime`).

Each figure of a run comes in the default size for the screen or at a paper's width (`size`:
"column" 3.5 in, "page" 7.16 in, the widths of a two-column IEEE page), with fonts and lines
scaled to match, and is written as PNG, PDF or SVG (`figure_bytes`). Spans of a recording with no
state at all (`gaps`) are shaded in every plot over time.

Imports matplotlib at module level (Agg backend, no windows); apart from it only
`analysis.convergence` uses matplotlib, and imports it on call. Functions return a `Figure` and
save it when given a path. Units: m, s; world frame (z up).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from contextlib import contextmanager
from itertools import combinations, pairwise
from pathlib import Path
from typing import Any, Final, Literal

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
from zenswarm.analysis.separation import INTRA_SETTLE_S
from zenswarm.analysis.timeseries import Series, series
from zenswarm.trajectory import Trajectory

SWARM_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
PAIR_COLOURS = ("#ff7f0e", "#9467bd", "#17becf", "#2ca02c", "#8c564b", "#e377c2", "#bcbd22", "#1f77b4")
MAX_PAIRS = 400
"""At most this many pair curves are drawn (the closest ones) in the distance figure."""
DPI = 150
PAPER_DPI = 300
Size = Literal["default", "column", "page"]
Format = Literal["png", "pdf", "svg"]
WIDTHS: Final[dict[str, float]] = {"column": 3.5, "page": 7.16}
"""Paper figure widths [in]: one column and the whole page of a two-column (IEEE) layout."""
GAP_COLOUR = "0.82"
TOP_VIEW_MAX_STRETCH = 4.0
"""The top view is drawn at equal aspect unless that would squeeze the tracks' thin side below
1/4 of the panel; then its y axis is stretched, and the title says by how much."""


def figsize(default: tuple[float, float], size: Size, aspect: float | None = None) -> tuple[float, float]:
    """(width, height) [in] of a figure: `default` on screen, else the paper width of `size` at
    height = width × `aspect` (default: the screen figure's aspect)."""
    if size == "default":
        return default
    w = WIDTHS[size]
    return (w, w * (aspect if aspect is not None else default[1] / default[0]))


@contextmanager
def style(size: Size) -> Iterator[float]:
    """matplotlib settings for a figure of `size` (fonts of 7 to 8 pt at paper widths); yields the
    factor for marker sizes and hand-set line widths."""
    if size == "default":
        yield 1.0
        return
    base = 7.0 if size == "column" else 8.0
    rc = {
        "font.size": base,
        "axes.titlesize": base,
        "axes.labelsize": base,
        "legend.fontsize": base - 1,
        "xtick.labelsize": base - 1,
        "ytick.labelsize": base - 1,
        "figure.titlesize": base + 1,
        "axes.linewidth": 0.6,
        "lines.linewidth": 0.8,
        "xtick.major.width": 0.6,
        "ytick.major.width": 0.6,
    }
    with plt.rc_context(rc):  # type: ignore[arg-type]
        yield 0.55 if size == "column" else 0.7


def gaps(traj: Trajectory) -> list[tuple[float, float]]:
    """(t_first, t_last) [s] of every span of samples with no state at all, between the run's first
    and last state (a realtime run that fell behind, a recorder restart); as metrics.json's gaps."""
    present = np.flatnonzero(np.isfinite(traj.position[:, :, 0]).any(axis=1))
    return [(float(traj.t[a + 1]), float(traj.t[b - 1])) for a, b in pairwise(present) if b > a + 1]


def shade_gaps(ax: Axes, spans: list[tuple[float, float]], dt: float) -> None:
    """Grey spans over the samples without a state (half a step either side)."""
    for a, b in spans:
        ax.axvspan(a - dt / 2, b + dt / 2, color=GAP_COLOUR, lw=0, zorder=0)


def gap_handle(spans: list[tuple[float, float]]) -> list[Any]:
    from matplotlib.patches import Patch

    return [Patch(color=GAP_COLOUR, label="no state recorded (gap)")] if spans else []


def pair_colours(n: int) -> list[str]:
    """`n` distinct colours for the inter-swarm pair combinations: the 8 of `PAIR_COLOURS`, then
    tab20 without its greys, then evenly spaced hues; never grey (intra-swarm) or black (closest)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    if n <= len(PAIR_COLOURS):
        return list(PAIR_COLOURS[:n])
    if n <= 18:
        tab = [to_hex(c) for k, c in enumerate(colormaps["tab20"].colors) if k not in (14, 15)]  # type: ignore[attr-defined]
        return tab[:n]
    hsv = colormaps["hsv"]
    return [to_hex(hsv(k / n)) for k in range(n)]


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
    return figure_bytes(fig, "png")


def figure_bytes(fig: Figure, fmt: Format = "png", dpi: int = DPI) -> bytes:
    """The figure rendered as PNG (at `dpi`), PDF or SVG (vector; fonts embedded as paths in SVG)."""
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    return buf.getvalue()


def close(fig: Figure) -> None:
    """Release a figure's memory (pyplot keeps a reference otherwise)."""
    plt.close(fig)


# ---------------------------------------------------------------------------------------------------
# (a) trajectories


def plot_trajectories(traj: Trajectory, path: Path | None = None, *, size: Size = "default") -> Figure:
    """3D paths coloured by swarm (○ start, □ end, ★ swarm target) with a top view (x–y)
    and the altitude over time (z–t, which shows vertical manoeuvres whatever the heading).

    The closest inter-swarm approach is drawn as a black segment between the two UAVs. The 3D box
    exaggerates the thin axes (at least 30 % of the longest side) so manoeuvres of a few metres show.
    The top view is at equal aspect, unless its tracks are so thin that the y axis must be stretched
    (`TOP_VIEW_MAX_STRETCH`): then its title names the stretch. Each track is labelled with its UAV
    id at its start; spans without any state are shaded in the altitude plot.
    """
    with style(size) as k:
        return _plot_trajectories(traj, path, size, k)


def _plot_trajectories(traj: Trajectory, path: Path | None, size: Size, k: float) -> Figure:
    pos = traj.position
    present = active_mask(traj.position, traj.velocity)
    colour = _swarm_colour(traj.swarm)
    fig = plt.figure(
        figsize=figsize((15, 7.5), size, 1.05 if size == "column" else None), layout="constrained"
    )
    ax3: Any = None
    if size == "column":  # one column: the top view above the altitude (a 3D view needs a page)
        grid = fig.add_gridspec(2, 1)
        top: Axes = fig.add_subplot(grid[0])
        side: Axes = fig.add_subplot(grid[1])
    else:
        grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1), wspace=0.08)
        ax3 = fig.add_subplot(grid[:, 0], projection="3d")
        top = fig.add_subplot(grid[0, 1])
        side = fig.add_subplot(grid[1, 1])
    last = _last_present(present)
    id_labels: list[Any] = []
    for n in range(len(traj.ids)):
        if not present[:, n].any():
            continue
        c = colour[traj.swarm[n]]
        x, y, z = pos[:, n, 0], pos[:, n, 1], pos[:, n, 2]
        first = int(np.argmax(present[:, n]))
        end = int(last[n])
        if ax3 is not None:
            ax3.plot(x, y, z, color=c, lw=1.2 * k)
            for at, marker in ((first, "o"), (end, "s")):
                ax3.scatter(
                    *pos[at, n],
                    color=c,
                    marker=marker,
                    s=30 * k * k,
                    edgecolors="k",
                    lw=0.5 * k,
                    depthshade=False,
                )
        for ax, (a, b) in ((top, (x, y)), (side, (traj.t, z))):
            ax.plot(a, b, color=c, lw=1.0 * k)
            ax.plot(a[first], b[first], "o", color=c, mec="k", mew=0.5 * k, ms=5 * k)
            ax.plot(a[end], b[end], "s", color=c, mec="k", mew=0.5 * k, ms=5 * k)
        id_labels.append(
            top.annotate(
                traj.ids[n],
                (x[first], y[first]),
                xytext=(-4 * k, 0),
                textcoords="offset points",
                ha="right",
                va="center",
                fontsize="x-small",
                color=c,
                bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.75},
            )
        )
    for lab in sorted(set(traj.swarm)):
        members = [n for n, s in enumerate(traj.swarm) if s == lab]
        g = traj.target[members[0]]
        top.plot(g[0], g[1], "*", color=colour[lab], mec="k", mew=0.7 * k, ms=14 * k)
        if ax3 is not None:
            ax3.scatter(
                *g, color=colour[lab], marker="*", s=220 * k * k, edgecolors="k", lw=0.7 * k, depthshade=False
            )
            ax3.text(g[0], g[1], g[2] + 3, f"  target {lab}", fontsize="small")

    closest = _closest_inter(traj)
    notes: list[tuple[Axes, tuple[float, float], str]] = []
    if closest is not None:
        k_c, i_c, j_c, d = closest
        seg = pos[k_c][[i_c, j_c]]
        if ax3 is not None:
            ax3.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="k", lw=2.0 * k)
        top.plot(seg[:, 0], seg[:, 1], color="k", lw=2.0 * k)
        t_c = float(traj.t[k_c])
        side.plot([t_c, t_c], seg[:, 2], color="k", lw=2.0 * k)
        side.axvline(t_c, color="k", ls=":", lw=0.8 * k)
        note = f"closest: {traj.ids[i_c]}–{traj.ids[j_c]} {d:.2f} m at {traj.t[k_c]:.1f} s"
        for ax, axis in ((top, 1), (side, 2)):
            notes.append(
                (ax, (float(seg[:, 0].mean()) if axis == 1 else t_c, float(seg[:, axis].mean())), note)
            )

    if ax3 is not None:
        finite = pos[present]
        lo, hi = finite.min(axis=0), finite.max(axis=0)
        lo, hi = np.minimum(lo, traj.target.min(axis=0)), np.maximum(hi, traj.target.max(axis=0))
        span = np.maximum(hi - lo, 1.0)
        ax3.set_box_aspect(tuple(np.maximum(span, 0.3 * span.max()) / span.max()), zoom=1.1)
        ax3.set_xlabel("x (m)", labelpad=10 * k)
        ax3.set_ylabel("y (m)", labelpad=10 * k)
        ax3.set_zlabel("z (m)", labelpad=0)
        for ax_3d in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
            ax_3d.set_major_locator(MaxNLocator(5))
        ax3.view_init(elev=22, azim=-60)
        ax3.set_title("3D trajectories (thin axes exaggerated)", fontsize="medium")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_title(_top_view_aspect(fig, top), fontsize="medium")
    spread_labels(fig, id_labels, 4 * k)
    for ax, xy, text in notes:  # in the corner away from the point, inside the panel
        (x_lo, x_hi), (y_lo, y_hi) = ax.get_xlim(), ax.get_ylim()
        right = (xy[0] - x_lo) / (x_hi - x_lo) < 0.5
        up = (xy[1] - y_lo) / (y_hi - y_lo) < 0.5
        ax.annotate(
            text,
            xy=xy,
            xytext=(0.98 if right else 0.02, 0.95 if up else 0.05),
            textcoords="axes fraction",
            ha="right" if right else "left",
            va="top" if up else "bottom",
            fontsize="small",
            arrowprops={"arrowstyle": "-", "color": "k", "lw": 0.6 * k},
            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.6", "alpha": 0.9},
            zorder=6,
        )
    spans = gaps(traj)
    shade_gaps(side, spans, traj.params.dt)
    side.set_title("altitude over time", fontsize="medium")
    side.set_xlabel("t (s)")
    pad = 0.015 * float(traj.t[-1] - traj.t[0])
    side.set_xlim(traj.t[0] - pad, traj.t[-1] + pad)
    side.set_ylabel("z (m)")
    for ax in (top, side):
        ax.grid(True, lw=0.4, alpha=0.5)
    handles = [Line2D([], [], color=colour[lab], lw=2 * k, label=f"swarm {lab}") for lab in sorted(colour)]
    handles += [
        Line2D([], [], ls="", marker="o", mfc="w", mec="k", ms=6 * k, label="start"),
        Line2D([], [], ls="", marker="s", mfc="w", mec="k", ms=6 * k, label="end"),
        Line2D([], [], ls="", marker="*", mfc="w", mec="k", ms=12 * k, label="target"),
    ]
    if closest is not None:
        handles.append(Line2D([], [], color="k", lw=2 * k, label="closest inter-swarm approach"))
    handles += gap_handle(spans)
    ncol = {"default": len(handles), "page": math.ceil(len(handles) / 2), "column": 3}[size]
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, fontsize="small", frameon=False)
    fig.suptitle(
        f"{traj.scenario}: trajectories ({len(traj.ids)} UAVs"
        + ("" if size == "column" else f", engine {traj.engine}")
        + ")",
        fontsize="large",
    )
    _save(fig, path)
    return fig


def _top_view_aspect(fig: Figure, top: Axes) -> str:
    """Set the top view to equal aspect if the tracks' thin side then keeps at least
    1/TOP_VIEW_MAX_STRETCH of the panel, else leave the y axis stretched; the title saying which."""
    fig.canvas.draw()  # the panel's size after the constrained layout
    box = top.get_window_extent()
    (x0, x1), (y0, y1) = top.get_xlim(), top.get_ylim()
    stretch = (box.height / max(y1 - y0, 1e-9)) / (box.width / max(x1 - x0, 1e-9))
    if stretch <= TOP_VIEW_MAX_STRETCH:
        top.set_aspect("equal", adjustable="datalim")
        return "top view (equal aspect)"
    return f"top view (y stretched ×{stretch:.0f}, not to scale)"


def spread_labels(fig: Figure, labels: list[Any], gap: float) -> None:
    """Move right-aligned point labels (annotations in offset points) apart vertically where they
    would overlap: each one that starts within a label's height of a label above it is pushed
    below it (a fan at each cluster of nearby points)."""
    if not labels:
        return
    fig.canvas.draw()
    to_pt = 72.0 / fig.dpi
    placed: list[tuple[float, float]] = []  # (x, y) of placed labels' anchors, in points
    height = labels[0].get_window_extent().height * to_pt * 1.05
    anchors = [(a, a.axes.transData.transform(a.xy)) for a in labels]
    for ann, (px, py) in sorted(anchors, key=lambda item: -item[1][1]):
        x, y = px * to_pt, py * to_pt
        target = y
        for qx, qy in placed:
            if abs(qx - x) < 6 * height and target > qy - height:
                target = qy - height
        placed.append((x, target))
        ann.xyann = (-gap, target - y)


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
    colour = dict(zip(combos, pair_colours(len(combos)), strict=True))
    return colour, combos


INTRA_DIP_COLOUR = "#c51b7d"
"""Intra-swarm distances below d0 after the swarms settled (acceptance A2) are drawn in this colour."""


def plot_distances(
    traj: Trajectory, path: Path | None = None, *, max_pairs: int = MAX_PAIRS, size: Size = "default"
) -> Figure:
    """Pairwise distances over time: overview (log scale) and a zoom on the closest inter-swarm approach.

    Inter-swarm pairs are coloured by swarm combination (distinct colours however many), intra-swarm
    pairs thin grey, where they dip below d0 after `INTRA_SETTLE_S` thick in `INTRA_DIP_COLOUR`; the
    closest inter-swarm pair black; the safe distance d0 is dashed; spans without any state are
    shaded. With more than `max_pairs` pairs only the `max_pairs` closest are drawn.
    """
    with style(size) as k:
        return _plot_distances(traj, path, max_pairs, size, k)


def _plot_distances(traj: Trajectory, path: Path | None, max_pairs: int, size: Size, lw: float) -> Figure:
    d0 = traj.params.d0
    pd = pair_distances(traj, _select_pairs(traj, max_pairs))
    colour, combos = _pair_style(pd)
    closest = _closest_inter(traj)
    fig, (ax, zoom) = plt.subplots(
        2,
        1,
        figsize=figsize((12, 8.5), size, 1.0 if size == "column" else None),
        layout="constrained",
        gridspec_kw={"height_ratios": (1.15, 1)},
    )
    t = pd.t
    spans = gaps(traj)
    settled = t >= INTRA_SETTLE_S - 1e-9
    dips = False
    for k in np.flatnonzero(~pd.inter):
        dist = pd.distance[:, k]
        ax.plot(t, dist, color="0.55", lw=0.6 * lw, alpha=0.7, zorder=1)
        zoom.plot(t, dist, color="0.55", lw=0.6 * lw, alpha=0.7, zorder=1)
        low = settled & (dist < d0)
        if low.any():
            dips = True
            below = np.where(low | np.r_[low[1:], False] | np.r_[False, low[:-1]], dist, np.nan)
            for a in (ax, zoom):
                a.plot(t, below, color=INTRA_DIP_COLOUR, lw=1.8 * lw, zorder=3)
    hot = None if closest is None else (closest[1], closest[2])
    for k in np.flatnonzero(pd.inter):
        la, lb = sorted(pd.labels[k])
        is_hot = hot == (int(pd.i[k]), int(pd.j[k]))
        line: dict[str, Any] = (
            {"color": "k", "lw": 2.2 * lw, "zorder": 4}
            if is_hot
            else {"color": colour[(la, lb)], "lw": 1.1 * lw, "zorder": 2}
        )
        ax.plot(t, pd.distance[:, k], **line)
        zoom.plot(t, pd.distance[:, k], **line)
    for a in (ax, zoom):
        shade_gaps(a, spans, traj.params.dt)
        a.axhline(d0, color="r", ls="--", lw=1.4 * lw, zorder=3)
        a.grid(True, which="both", lw=0.4, alpha=0.5)
        a.set_xlabel("t (s)")
        a.set_ylabel("distance (m)")
    finite = pd.distance[np.isfinite(pd.distance)]
    if finite.size:
        ax.set_yscale("log")
        ax.set_ylim(max(0.5, 0.7 * min(float(finite.min()), d0)), 1.3 * float(finite.max()))
    ax.set_xlim(t[0], t[-1])
    ax.set_title("all pairs (log scale)", fontsize="medium")

    handles: list[Any] = [
        Line2D([], [], color=colour[c], lw=1.5 * lw, label=f"inter-swarm {c[0]}–{c[1]}")
        for c in combos
        if any(tuple(sorted(pd.labels[k])) == c for k in np.flatnonzero(pd.inter))
    ]
    if (~pd.inter).any():
        handles.append(Line2D([], [], color="0.55", lw=0.8 * lw, label="intra-swarm"))
    if dips:
        label = f"intra-swarm below d0 (t ≥ {INTRA_SETTLE_S:g} s)"
        handles.append(Line2D([], [], color=INTRA_DIP_COLOUR, lw=1.8 * lw, label=label))
    handles.append(Line2D([], [], color="r", ls="--", lw=1.4 * lw, label=f"safe distance d0 = {d0:g} m"))
    handles += gap_handle(spans)
    if closest is not None:
        n, a, b, d = closest
        tc = float(traj.t[n])
        label = f"closest inter-swarm: {traj.ids[a]}–{traj.ids[b]}, {d:.2f} m at t = {tc:.1f} s"
        handles.append(Line2D([], [], color="k", lw=2.2 * lw, label=label))
        ax.plot(tc, d, "o", mfc="none", mec="k", ms=10 * lw, mew=1.5 * lw, zorder=5)
        zoom.plot(tc, d, "o", mfc="none", mec="k", ms=10 * lw, mew=1.5 * lw, zorder=5)
        zoom.annotate(
            f"{d:.2f} m\n{traj.ids[a]}–{traj.ids[b]}\nt = {tc:.1f} s",
            xy=(tc, d),
            xytext=(30 * lw, -8 * lw),
            textcoords="offset points",
            fontsize="medium",
            va="top",
            arrowprops={"arrowstyle": "->", "color": "k"},
            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.5"},
        )
        zoom.set_xlim(tc - 8.0, tc + 8.0)
        zoom.set_ylim(min(d0 - 2.0, d - 1.0), max(d0 + 10.0, d + 5.0))
        what = "zoom" if size == "column" else "zoom on the closest inter-swarm approach"
        zoom.set_title(f"{what} (±8 s around t = {tc:.1f} s)", fontsize="medium")
    else:
        zoom.set_ylim(0.0, 4.0 * d0)
        zoom.set_title("no inter-swarm pair: distances below 4·d0", fontsize="medium")
    shown = (
        f"{pd.i.size} closest of {len(traj.ids) * (len(traj.ids) - 1) // 2} pairs"
        if pd.i.size < (len(traj.ids) * (len(traj.ids) - 1) // 2)
        else f"{pd.i.size} pairs"
    )
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncol=min(len(handles), 2 if size == "column" else 3),
        fontsize="small",
        frameon=False,
    )
    fig.suptitle(f"{traj.scenario}: pairwise distances ({shown})", fontsize="large")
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


# ---------------------------------------------------------------------------------------------------
# (c) per-UAV time series


def _member_colours(traj: Trajectory) -> list[str]:
    """A colour per UAV: its swarm's, lighter for each further member (so members stay apart)."""
    from matplotlib.colors import to_hex, to_rgb

    base = _swarm_colour(traj.swarm)
    out, seen = [], dict.fromkeys(base, 0)
    sizes = {lab: traj.swarm.count(lab) for lab in base}
    for lab in traj.swarm:
        m, n = seen[lab], sizes[lab]
        seen[lab] += 1
        mix = 0.55 * m / max(n - 1, 1)
        r, g, b = ((1 - mix) * c + mix for c in to_rgb(base[lab]))
        out.append(to_hex((r, g, b)))
    return out


def plot_timeseries(
    traj: Trajectory, path: Path | None = None, *, size: Size = "default", s: Series | None = None
) -> Figure:
    """Per UAV over time: speed, turn rate, flight-path angle (pitch), the nearest UAV of another
    and of the same swarm (d0 dashed; intra-swarm dips below d0 after `INTRA_SETTLE_S` marked), and
    when the avoidance rule was active (`analysis.timeseries`: replayed on the recorded states).
    One colour family per swarm, lighter per member; spans without any state shaded."""
    with style(size) as k:
        return _plot_timeseries(traj, series(traj) if s is None else s, path, size, k)


def _plot_timeseries(traj: Trajectory, s: Series, path: Path | None, size: Size, k: float) -> Figure:
    d0 = traj.params.d0
    colours = _member_colours(traj)
    n = len(traj.ids)
    heights = (1, 1, 1, 1.2, 1.2, 0.25 + 0.09 * min(n, 40))
    fig, axes = plt.subplots(
        6,
        1,
        figsize=figsize((10, 13), size, 1.9 if size == "column" else 1.35),
        sharex=True,
        layout="constrained",
        gridspec_kw={"height_ratios": heights},
    )
    spd, turn, pitch, inter, intra, avoid = axes
    t = s.t
    deg = 180 / math.pi
    for u in range(n):
        c = colours[u]
        spd.plot(t, s.speed[:, u], color=c, lw=0.9 * k)
        turn.plot(t, s.turn_rate[:, u] * deg, color=c, lw=0.9 * k)
        pitch.plot(t, s.pitch[:, u] * deg, color=c, lw=0.9 * k)
        inter.plot(t, s.min_inter[:, u], color=c, lw=0.9 * k)
        intra.plot(t, s.min_intra[:, u], color=c, lw=0.9 * k)
        on = s.avoidance[:, u] & s.present[:, u]
        if on.any():  # one bar per run of active samples
            edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
            bars = [(float(t[a]), float(t[b - 1] - t[a]) + traj.params.dt) for a, b in edges.reshape(-1, 2)]
            avoid.broken_barh(bars, (n - 1 - u - 0.4, 0.8), color=c, lw=0)
    low = (t[:, None] >= INTRA_SETTLE_S - 1e-9) & (s.min_intra < d0)
    if low.any():
        kk, uu = np.nonzero(low)
        intra.plot(t[kk], s.min_intra[kk, uu], "o", ms=3 * k, color=INTRA_DIP_COLOUR, zorder=4)
    spd.set_ylabel("speed (m/s)")
    turn.set_ylabel("turn rate (°/s)")
    pitch.set_ylabel("pitch (°)")
    inter.set_ylabel("nearest other-\nswarm UAV (m)")
    intra.set_ylabel("nearest same-\nswarm UAV (m)")
    finite = s.min_inter[np.isfinite(s.min_inter)]
    if finite.size:
        inter.set_yscale("log")
        lo, hi = 0.8 * min(float(finite.min()), d0), 1.2 * float(finite.max())
        inter.set_ylim(lo, hi)
        ticks = [x for x in (d0, 20, 50, 100, 200, 500, 1000, 2000, 5000) if lo <= x <= hi]
        inter.set_yticks(ticks, [f"{x:g}" for x in ticks])
        inter.minorticks_off()
    fin_intra = s.min_intra[np.isfinite(s.min_intra)]
    if fin_intra.size:
        intra.set_ylim(0.0, 1.1 * max(float(np.percentile(fin_intra, 99)), 2 * d0))
    for a in (inter, intra):
        a.axhline(d0, color="r", ls="--", lw=1.2 * k, zorder=3)
    every = math.ceil(n / 40)  # at most 40 id labels
    rows = range(n - 1, -1, -every)
    avoid.set_yticks(list(rows), [traj.ids[n - 1 - r] for r in rows], fontsize="x-small")
    avoid.set_ylim(-0.6, n - 0.4)
    avoid.set_ylabel("avoidance\nactive")
    avoid.set_xlabel("t (s)")
    spans = gaps(traj)
    pad = 0.01 * float(t[-1] - t[0])
    for a in axes:
        shade_gaps(a, spans, traj.params.dt)
        a.grid(True, lw=0.4, alpha=0.5)
        a.set_xlim(t[0] - pad, t[-1] + pad)
    colour = _swarm_colour(traj.swarm)
    handles: list[Any] = [
        Line2D([], [], color=colour[lab], lw=2 * k, label=f"swarm {lab}") for lab in sorted(colour)
    ]
    handles.append(Line2D([], [], color="r", ls="--", lw=1.2 * k, label=f"d0 = {d0:g} m"))
    if low.any():
        handles.append(
            Line2D([], [], ls="", marker="o", ms=4 * k, color=INTRA_DIP_COLOUR, label="intra-swarm below d0")
        )
    handles += gap_handle(spans)
    ncol = len(handles) if size != "column" else math.ceil(len(handles) / 2)
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, fontsize="small", frameon=False)
    fig.suptitle(f"{traj.scenario}: per-UAV time series ({n} UAVs)", fontsize="large")
    _save(fig, path)
    return fig


# ---------------------------------------------------------------------------------------------------
# (d) animation


def animation_frames(traj: Trajectory, every: int) -> list[int]:
    """The samples an animation shows: every `every`-th from 0, and the last one."""
    frames = list(range(0, len(traj.t), every))
    if frames[-1] != len(traj.t) - 1:
        frames.append(len(traj.t) - 1)
    return frames


def animate(traj: Trajectory, every: int, *, size: Size = "default", tail_s: float = 10.0) -> Any:
    """A `matplotlib.animation.FuncAnimation` of the top view, one frame per sample of
    `animation_frames`: each UAV a dot in its swarm's colour with its last `tail_s` of track, the
    targets ★, the whole tracks faint, the time and the minimum inter-swarm distance so far in the
    title. Equal aspect unless the tracks are too thin (as the trajectories figure, then flagged)."""
    from matplotlib.animation import FuncAnimation

    with style(size) as k:
        pos = traj.position
        colour = _swarm_colour(traj.swarm)
        cols = [colour[lab] for lab in traj.swarm]
        fig, ax = plt.subplots(figsize=figsize((8, 5), size, 0.65), layout="constrained")
        for u in range(len(traj.ids)):
            ax.plot(pos[:, u, 0], pos[:, u, 1], color=cols[u], lw=0.5 * k, alpha=0.25)
        for lab in sorted(colour):
            g = traj.target[traj.swarm.index(lab)]
            ax.plot(g[0], g[1], "*", color=colour[lab], mec="k", mew=0.6 * k, ms=12 * k)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, lw=0.4, alpha=0.5)
        aspect = _top_view_aspect(fig, ax)
        dots = ax.scatter(
            pos[0, :, 0], pos[0, :, 1], c=cols, s=25 * k * k, edgecolors="k", linewidths=0.4 * k, zorder=4
        )
        tails = [ax.plot([], [], color=cols[u], lw=1.4 * k)[0] for u in range(len(traj.ids))]
        labels = [
            ax.annotate(
                uid, (0, 0), xytext=(3, 3), textcoords="offset points", fontsize="x-small", color=cols[u]
            )
            for u, uid in enumerate(traj.ids)
        ]
        title = ax.set_title("", fontsize="medium")
        handles = [
            Line2D([], [], ls="", marker="o", color=colour[lab], label=f"swarm {lab}")
            for lab in sorted(colour)
        ]
        ax.legend(handles=handles, loc="upper right", fontsize="x-small", ncol=2, framealpha=0.8)
        s = series(traj)
        nearest = np.where(np.isfinite(s.min_inter), s.min_inter, np.inf).min(axis=1)
        running = np.minimum.accumulate(nearest)
        tail = max(1, round(tail_s / traj.params.dt))
        frames = animation_frames(traj, every)

        def draw(kk: int) -> list[Any]:
            here = np.isfinite(pos[kk, :, 0])
            dots.set_offsets(np.where(here[:, None], pos[kk, :, :2], np.nan))
            for u, line in enumerate(tails):
                line.set_data(pos[max(0, kk - tail) : kk + 1, u, 0], pos[max(0, kk - tail) : kk + 1, u, 1])
                labels[u].xy = (pos[kk, u, 0], pos[kk, u, 1])
                labels[u].set_visible(bool(here[u]))
            d = running[kk]
            closest = f", min inter-swarm so far {d:.2f} m" if math.isfinite(d) else ""
            title.set_text(f"{traj.scenario}, t = {traj.t[kk]:6.1f} s{closest}   [{aspect}]")
            return [dots, *tails, *labels, title]

        return FuncAnimation(fig, draw, frames=frames, blit=False, repeat=False)


def save_animation(anim: Any, path: Path, fps: int) -> None:
    """Write `anim` as a GIF (Pillow) or, for a `.mp4` path, with ffmpeg (FFMpegWriter)."""
    from matplotlib.animation import FFMpegWriter, PillowWriter

    writer = FFMpegWriter(fps=fps) if path.suffix == ".mp4" else PillowWriter(fps=fps)
    anim.save(str(path), writer=writer, dpi=100)


# ---------------------------------------------------------------------------------------------------
# (e) a battery


INTER_KEY = "min_inter_swarm_distance_m"
INTRA_KEY = "min_intra_swarm_distance_m"


def plot_battery(rows: list[dict[str, Any]], title: str, *, size: Size = "default") -> Figure:
    """A battery's scenes (`analysis.battery_run` rows) in two panels: the minimum inter-swarm
    distance (left) and the minimum intra-swarm distance at t ≥ 20 s (right, acceptance A2) of each
    scene, grouped by its number of swarms: every scene a dot (failed scenes red ×, jittered
    sideways), the median a bar; d0 dashed, the count below d0 per group written under it."""
    with style(size) as k:
        ok = [r for r in rows if "error" not in r]
        groups = sorted({int(r["swarms"]) for r in ok})
        d0s = sorted({float(r["d0"]) for r in ok})
        fig, axes = plt.subplots(
            1,
            2,
            figsize=figsize((11, 4.8), size, 0.75 if size == "column" else 0.45),
            layout="constrained",
            sharey=True,
        )
        rng = np.random.default_rng(0)
        for ax, key, name in (
            (axes[0], INTER_KEY, "min inter-swarm distance (m)"),
            (axes[1], INTRA_KEY, f"min intra-swarm distance, t ≥ {INTRA_SETTLE_S:g} s (m)"),
        ):
            below_counts = []
            for g_i, g in enumerate(groups):
                vals = [
                    (r[key], bool(r["passed"]))
                    for r in ok
                    if int(r["swarms"]) == g and r.get(key) is not None
                ]
                if not vals:
                    below_counts.append("")
                    continue
                d = np.array([v for v, _ in vals], dtype=np.float64)
                passed = np.array([p for _, p in vals], dtype=np.bool_)
                x = g_i + rng.uniform(-0.18, 0.18, len(d))
                ax.plot(x[passed], d[passed], "o", ms=4 * k, color="#1f77b4", alpha=0.7, mec="none")
                ax.plot(x[~passed], d[~passed], "x", ms=5 * k, color="#d62728", mew=1.2 * k)
                med = float(np.median(d))
                ax.plot([g_i - 0.3, g_i + 0.3], [med, med], color="k", lw=2 * k)
                below = int((d < min(d0s)).sum())
                below_counts.append(f"{below}/{len(d)} < d0")
            for d0 in d0s:
                ax.axhline(d0, color="r", ls="--", lw=1.2 * k)
            ax.set_xticks(
                range(len(groups)), [f"{g} swarms\n{c}" for g, c in zip(groups, below_counts, strict=True)]
            )
            ax.set_ylabel(name)
            ax.grid(True, axis="y", lw=0.4, alpha=0.5)
        values = [float(r[key]) for r in ok for key in (INTER_KEY, INTRA_KEY) if r.get(key) is not None]
        if values:
            lo, hi = min([*values, *d0s]), max([*values, *d0s])
            axes[0].set_ylim(lo - 0.08 * (hi - lo) - 0.5, hi + 0.08 * (hi - lo) + 0.5)
        handles = [
            Line2D(
                [],
                [],
                ls="",
                marker="o",
                color="#1f77b4",
                label="scene passed (inter-swarm ≥ d0, all arrived)",
            ),
            Line2D([], [], ls="", marker="x", color="#d62728", label="scene failed"),
            Line2D([], [], color="k", lw=2 * k, label="median"),
            Line2D(
                [],
                [],
                color="r",
                ls="--",
                lw=1.2 * k,
                label="d0 = " + ", ".join(f"{d:g}" for d in d0s) + " m",
            ),
        ]
        fig.legend(
            handles=handles,
            loc="outside lower center",
            ncol=4 if size != "column" else 2,
            fontsize="small",
            frameon=False,
        )
        passed_n = sum(1 for r in rows if r.get("passed"))
        fig.suptitle(f"{title}: {len(rows)} scenes, {passed_n} passed", fontsize="large")
        return fig


def plot_all(traj: Trajectory, *, fmt: Format = "png", size: Size = "default") -> dict[str, bytes]:
    """The run's figures as bytes of `fmt`: {'trajectories.png': …, 'distances.png': …,
    'timeseries.png': …} (the suffix is `fmt`), each at `size`."""
    out: dict[str, bytes] = {}
    dpi = DPI if size == "default" else PAPER_DPI
    for name, make in (
        ("trajectories", plot_trajectories),
        ("distances", plot_distances),
        ("timeseries", plot_timeseries),
    ):
        fig = make(traj, size=size)
        try:
            out[f"{name}.{fmt}"] = figure_bytes(fig, fmt, dpi)
        finally:
            close(fig)
    return out


__all__ = [
    "animate",
    "close",
    "figure_bytes",
    "figure_png",
    "plot_all",
    "plot_battery",
    "plot_distances",
    "plot_realtime",
    "plot_timeseries",
    "plot_trajectories",
    "save_animation",
]
