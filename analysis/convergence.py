"""Convergence plot of a `zenswarm optimize` run: objective per generation and each parameter's path.

Top: best and median objective J per generation (J = mean F − safety term; see
zenswarm.optimize.objective), plus the best-so-far. Below: one panel per optimised parameter in
natural units — the generation's best candidate (dots) and the CMA-ES mean (line), the search bounds
dashed, the published default dotted; weights on a log scale. Imports matplotlib (Agg) on call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def plot_convergence(history: Sequence[dict[str, Any]], names: Sequence[str], path: Path) -> Path:
    """Write the figure to `path` (PNG) and return it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    from zenswarm.optimize.space import BOUNDS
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
    ax.set_xlabel("generation")
    ax.set_ylabel("objective J")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(
        f"CMA-ES convergence, {len(history)} generations; J = mean F − 2·(violating scenes) − depth term",
        fontsize=10,
    )
    published = Params()
    for n, name in enumerate(names):
        b = BOUNDS[name]
        a = fig.add_subplot(grid[1 + n // ncols, n % ncols])
        a.plot(gens, [h["best_params"][name] for h in history], ".", ms=4, alpha=0.6, label="best candidate")
        a.plot(gens, [h["mean_params"][name] for h in history], "-", lw=1.4, label="CMA-ES mean")
        ref = published.k_cpa_effective if name == "k_cpa" else float(getattr(published, name))
        a.axhline(ref, color="tab:green", ls=":", lw=1.2, label="published/default")
        for edge in (b.lo, b.hi):
            a.axhline(edge, color="gray", ls="--", lw=0.6)
        if b.scale == "log":
            a.set_yscale("log")
        a.set_title(f"{name} [{b.unit}]", fontsize=9)
        a.tick_params(labelsize=7)
        a.xaxis.set_major_locator(MaxNLocator(integer=True, nbins=5))
        a.grid(alpha=0.3)
        if n == 0:
            a.legend(fontsize=6, loc="best")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
