"""Figures of a sweep from its results.csv rows (matplotlib, Agg, imported on call).

* `by-<key>.png`, per grid key with at least two values: the minimum inter-swarm distance, the
  minimum intra-swarm distance (t ≥ 20 s) and the share of violating runs (inter-swarm violations
  > 0) against the key's values; per value the median (line), the interquartile range (box), the
  range (whiskers) and every run (dots), pooled over scenes, seeds and the other keys; d0 dashed.
* `heatmap-<key1>-<key2>.png`: median minimum inter-swarm distance and share of violating runs over
  two keys (pooled over the rest), every cell annotated.

Runs for which a key does not apply (an empty cell: an avoidance parameter of another rule) are
left out of that key's figures.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from zenswarm.sweep.plan import Value, format_value

Row = dict[str, str]
INTER = "min_inter_swarm_distance_m"
INTRA = "min_intra_swarm_distance_m"
VIOLATIONS = "violations"
D0 = "safe_distance_m"


def _num(text: str) -> float | None:
    if text == "":
        return None
    try:
        x = float(text)
    except ValueError:
        return None
    return x if math.isfinite(x) else None


def _violating(row: Row) -> bool | None:
    v = _num(row.get(VIOLATIONS, ""))
    return None if v is None else v > 0


def _d0s(rows: Sequence[Row]) -> list[float]:
    return sorted({d for r in rows if (d := _num(r.get(D0, ""))) is not None})


def _safe_name(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key)


def render(
    rows: Sequence[Row],
    grid: dict[str, list[Value]],
    out: Path,
    heatmap: tuple[str, str] | None = None,
) -> list[Path]:
    """Write the figures for `rows` into `out`; returns their paths. `heatmap` defaults to the first
    two keys with at least two values (no heat map if there are fewer)."""
    import matplotlib

    matplotlib.use("Agg")
    swept = [k for k, vs in grid.items() if len(vs) >= 2]
    written = []
    for key in swept:
        path = out / f"by-{_safe_name(key)}.png"
        _by_key(rows, key, [format_value(v) for v in grid[key]], path)
        written.append(path)
    pair = heatmap or ((swept[0], swept[1]) if len(swept) >= 2 else None)
    if pair is not None:
        a, b = pair
        path = out / f"heatmap-{_safe_name(a)}-{_safe_name(b)}.png"
        _heatmap(rows, a, [format_value(v) for v in grid[a]], b, [format_value(v) for v in grid[b]], path)
        written.append(path)
    return written


def _d0_line(ax: Any, d0s: list[float]) -> None:
    for n, d0 in enumerate(d0s):
        ax.axhline(
            d0, color="crimson", ls="--", lw=1.2, label=f"d0 = {d0:g} m" if n == 0 or len(d0s) > 1 else None
        )


def _by_key(rows: Sequence[Row], key: str, labels: list[str], path: Path) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    groups = [[r for r in rows if r.get(key) == lab] for lab in labels]
    xs = list(range(len(labels)))
    d0s = _d0s(rows)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), layout="constrained")
    panels = (
        (INTER, "min inter-swarm distance [m]"),
        (INTRA, "min intra-swarm distance, t ≥ 20 s [m]"),
    )
    for ax, (metric, ylabel) in zip(axes[:2], panels, strict=True):
        values = [[x for r in g if (x := _num(r.get(metric, ""))) is not None] for g in groups]
        for x, vs in zip(xs, values, strict=True):
            if not vs:
                continue
            lo, hi = min(vs), max(vs)
            q1, q3 = _quantile(vs, 0.25), _quantile(vs, 0.75)
            ax.vlines(x, lo, hi, color="0.35", lw=1)
            ax.hlines([lo, hi], x - 0.08, x + 0.08, color="0.35", lw=1)
            ax.add_patch(
                Rectangle((x - 0.18, q1), 0.36, max(q3 - q1, 1e-9), fc="tab:blue", alpha=0.25, ec="tab:blue")
            )
            jitter = [(i % 7 - 3) * 0.025 for i in range(len(vs))]
            ax.scatter([x + j for j in jitter], vs, s=9, color="tab:blue", alpha=0.45, zorder=3, lw=0)
        med = [(x, statistics.median(vs)) for x, vs in zip(xs, values, strict=True) if vs]
        numeric = all(_num(lab) is not None for lab in labels)  # no line between categories
        if med:
            ax.plot(
                *zip(*med, strict=True),
                "o-" if numeric else "o",
                color="tab:blue",
                lw=2,
                ms=6,
                label="median",
                zorder=4,
            )
        _d0_line(ax, d0s)
        ax.set_ylabel(ylabel)
        ax.set_title(ylabel.split(" [")[0])
        ax.legend(loc="best", fontsize=8)
    share = []
    for g in groups:
        flags = [v for r in g if (v := _violating(r)) is not None]
        share.append((sum(flags), len(flags)))
    ax = axes[2]
    ax.bar(xs, [k / n if n else 0.0 for k, n in share], color="tab:red", alpha=0.7, width=0.5)
    for x, (k, n) in zip(xs, share, strict=True):
        ax.text(x, (k / n if n else 0.0) + 0.02, f"{k}/{n}", ha="center", va="bottom", fontsize=9)
    ax.set_ylim(0, 1.12)
    ax.set_ylabel("share of runs with inter-swarm violations")
    ax.set_title("violating runs (some pair < d0)")
    for a in axes:
        a.set_xticks(xs, labels)
        a.set_xlim(-0.6, len(xs) - 0.4)
        a.set_xlabel(key)
        a.grid(axis="y", alpha=0.3)
    n_runs = sum(len(g) for g in groups)
    fig.suptitle(
        f"sweep over {key}: {n_runs} runs (scenes × seeds × other keys pooled per value); "
        "median, interquartile box, min–max whiskers, every run as a dot"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _quantile(vs: list[float], q: float) -> float:
    s = sorted(vs)
    pos = q * (len(s) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def _heatmap(
    rows: Sequence[Row], a: str, a_labels: list[str], b: str, b_labels: list[str], path: Path
) -> None:
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import Normalize, TwoSlopeNorm

    dist = np.full((len(b_labels), len(a_labels)), np.nan)
    share = np.full_like(dist, np.nan)
    counts: dict[tuple[int, int], tuple[int, int]] = {}
    for i, lb in enumerate(b_labels):
        for j, la in enumerate(a_labels):
            cell = [r for r in rows if r.get(a) == la and r.get(b) == lb]
            ds = [x for r in cell if (x := _num(r.get(INTER, ""))) is not None]
            flags = [v for r in cell if (v := _violating(r)) is not None]
            if ds:
                dist[i, j] = statistics.median(ds)
            if flags:
                share[i, j] = sum(flags) / len(flags)
                counts[(i, j)] = (sum(flags), len(flags))
    d0s = _d0s(rows)
    fig, (left, right) = plt.subplots(
        1,
        2,
        figsize=(max(9.0, 2.2 * len(a_labels) + 4), max(4.0, 0.7 * len(b_labels) + 2.5)),
        layout="constrained",
    )
    finite = dist[np.isfinite(dist)]
    norm: Normalize
    if finite.size and d0s and finite.min() < d0s[0] < finite.max():
        norm = TwoSlopeNorm(vcenter=d0s[0], vmin=float(finite.min()), vmax=float(finite.max()))
    else:
        norm = Normalize(
            vmin=float(finite.min()) if finite.size else 0.0, vmax=float(finite.max()) if finite.size else 1.0
        )
    im = left.imshow(dist, cmap="RdYlGn", norm=norm, aspect="auto", origin="lower")
    d0_text = f"\n(d0 = {d0s[0]:g} m: the colour scale's centre)" if isinstance(norm, TwoSlopeNorm) else ""
    fig.colorbar(im, ax=left, label="distance [m]")
    im2 = right.imshow(share, cmap="Reds", vmin=0.0, vmax=1.0, aspect="auto", origin="lower")
    fig.colorbar(im2, ax=right, label="share of runs")
    for i in range(len(b_labels)):
        for j in range(len(a_labels)):
            if np.isfinite(dist[i, j]):
                left.text(j, i, f"{dist[i, j]:.2f} m", ha="center", va="center", fontsize=9)
            if (i, j) in counts:
                k, n = counts[(i, j)]
                colour = "white" if share[i, j] > 0.6 else "black"
                right.text(j, i, f"{k}/{n}", ha="center", va="center", fontsize=9, color=colour)
    titles = (
        f"median min inter-swarm distance{d0_text}",
        "runs with inter-swarm violations (some pair < d0)",
    )
    for ax, title in zip((left, right), titles, strict=True):
        ax.set_xticks(range(len(a_labels)), a_labels)
        ax.set_yticks(range(len(b_labels)), b_labels)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.set_title(title)
    fig.suptitle(f"{a} × {b}: pooled over scenes, seeds and the other keys")
    fig.savefig(path, dpi=110)
    plt.close(fig)
