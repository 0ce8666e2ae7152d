"""Convergence plot of a `zenswarm optimize` run: objective per generation and each parameter's path.

Top: best and median objective J per generation (J = mean F − safety terms, inter- and intra-swarm;
see zenswarm.optimize.objective), plus the best-so-far. Below: one panel per optimised parameter in
natural units — the generation's best candidate (dots), the CMA-ES mean (line) and the start (star),
the search bounds dashed, the published value dotted (weights scaled to the run's w4, since the model
is scale-invariant in w); weights on a log scale. Each panel's title gives the final mean, marked when it
sits on a bound. Imports matplotlib (Agg) on call.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

_WEIGHTS = ("w1", "w2", "w3", "w4")


def _fmt(v: float) -> str:
    return f"{v:.3g}" if 1e-2 <= abs(v) < 1e4 or v == 0 else f"{v:.1e}"


def plot_convergence(
    history: Sequence[dict[str, Any]],
    names: Sequence[str],
    path: Path,
    *,
    start: Mapping[str, float] | None = None,
    w4: float | None = None,
    rule: str = "paper",
) -> Path:
    """Write the figure to `path` (PNG) and return it.

    `start`: the decoded x0 (drawn as a star before generation 0); `w4`: the run's w4 when it is held
    fixed, to scale the published weights to it; `rule`: the avoidance rule tuned (its defaults are
    the reference lines of its parameters).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    from zenswarm.optimize.space import bounds_for, param_value
    from zenswarm.params import Params

    gens = [h["generation"] for h in history]
    ncols = 4 if len(names) > 6 else 3 if len(names) > 2 else max(1, len(names))
    nrows = math.ceil(len(names) / ncols)
    fig = plt.figure(figsize=(3.6 * ncols, 3.4 + 2.3 * nrows), layout="constrained")
    grid = fig.add_gridspec(nrows + 1, ncols, height_ratios=[1.6] + [1.0] * nrows)
    ax = fig.add_subplot(grid[0, :])
    best = [h["best"] for h in history]
    med = [h["median"] for h in history]
    ever = [h["best_ever"] for h in history]
    ax.plot(gens, best, "o-", ms=3, lw=1.2, label="best of generation")
    ax.plot(gens, med, "s-", ms=3, lw=1.0, alpha=0.8, label="median of generation")
    ax.plot(gens, ever, "--", lw=1.0, color="k", alpha=0.7, label="best so far")
    lo = min(min(best), min(med))
    if lo < -0.5:  # violations push J below −2: symlog keeps the F ∈ [0, 1] range readable
        ax.set_yscale("symlog", linthresh=1.0, linscale=4.0)
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.axhspan(lo * 1.5, -1.0, color="tab:red", alpha=0.06, lw=0)
        ax.text(
            0.01,
            0.04,
            "J < −1: some scene violates d0 = 15 m",
            transform=ax.transAxes,
            fontsize=7,
            color="tab:red",
        )
    ax.set_xlabel("generation (each sees new seeded scenes, so J is noisy)")
    ax.set_ylabel("objective J")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(gens[0] - 1, max(gens[-1], gens[0] + 1) + 0.5)  # whole generations, the start star
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(
        f"CMA-ES convergence, {len(history)} generations; "
        "J = mean F − 2·(scenes with inter- or intra-swarm violations) − depth term",
        fontsize=10,
    )
    published = Params(avoidance=rule)
    bounds = bounds_for(published)
    w_scale = 1.0 if w4 is None else w4 / published.w4
    for n, name in enumerate(names):
        b = bounds[name]
        a = fig.add_subplot(grid[1 + n // ncols, n % ncols])
        a.plot(gens, [h["best_params"][name] for h in history], ".", ms=4, alpha=0.6, label="best candidate")
        a.plot(gens, [h["mean_params"][name] for h in history], "-", lw=1.4, label="CMA-ES mean")
        if start is not None and name in start:
            a.plot([gens[0] - 0.5], [start[name]], "*", ms=8, color="tab:purple", label="start")
        ref = param_value(published, name)
        scaled = name in _WEIGHTS and w_scale != 1.0
        ref = ref * w_scale if scaled else ref
        label = "published (scaled to w4)" if scaled else "published/default"
        a.axhline(ref, color="tab:green", ls=":", lw=1.2, label=label)
        for edge in (b.lo, b.hi):
            a.axhline(edge, color="gray", ls="--", lw=0.6)
        if b.scale == "log":
            a.set_yscale("log")
        final = float(history[-1]["mean_params"][name])
        span = (math.log10(b.hi) - math.log10(b.lo)) if b.scale == "log" else b.hi - b.lo
        at = [
            e
            for e in (b.lo, b.hi)
            if abs((math.log10(final) - math.log10(e)) if b.scale == "log" else final - e) <= 1e-6 * span
        ]
        tag = " (on bound)" if at else ""
        a.set_title(f"{name} [{b.unit}] → {_fmt(final)}{tag}", fontsize=9, color="tab:red" if at else "black")
        a.tick_params(labelsize=7)
        a.xaxis.set_major_locator(MaxNLocator(integer=True, nbins=5))
        a.set_xlim(gens[0] - 1, max(gens[-1], gens[0] + 1) + 0.5)
        a.grid(alpha=0.3)
        if n == 0:
            a.legend(fontsize=6, loc="best")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
