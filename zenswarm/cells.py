"""Spatial interest (pure): the coarse airspace cells UAV states are published under, and which of
them a UAV must hear.

The airspace is cut into square columns of side `size` [m] in x and y (altitude is ignored). A UAV
at (x, y) is in cell `"{floor(x/size)}_{floor(y/size)}"`; it publishes its state of tick k under
the cell of its tick-k position (`zenswarm.keys.state`).

**The rule that keeps a lockstep run exact.** The communication model (`zenswarm.comm`) drops every
message over more than `range` metres at sending, so the decision of tick k+1 of UAV i can use only
states of tick k from UAVs within `range` of p_i(k). Those lie in `needed(p_i(k))`, the cells
within `range` of p_i(k) in x and y. UAV i is ready for tick k+1 when it holds every state of tick
k in those cells; the clock's `Tick` gives, per cell, how many it received. For that count to be
reachable i must have been subscribed to those cells before their states were put: i re-subscribes
(`Interest.update`) right after it computes p_i(k-1) and before it publishes that state, to the
cells within `range + margin` of p_i(k-1), and since the clock sends tick k only once it holds that
state, the subscription reached the router before any tick-k state can (one router: its links are
FIFO). A UAV flies at most `step` metres a tick, so with `margin ≥ step` the cells within `range`
of p_i(k) are covered. States that arrive from other subscribed cells are out of range: the
communication model drops them, so what reaches a decision is exactly what all-to-all delivers.

**Hysteresis.** A UAV keeps its subscriptions while they still cover `range + step` around it, and
only then re-subscribes to `range + margin` (margin > step): one re-subscription per
(margin − step) metres flown instead of one per cell border crossed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


def cell_of(x: float, y: float, size: float) -> str:
    """The key chunk of the cell holding (x, y)."""
    return f"{math.floor(x / size)}_{math.floor(y / size)}"


def cells_within(x: float, y: float, radius: float, size: float) -> frozenset[str]:
    """Every cell with a point within `radius` of (x, y) in the plane (closed)."""
    return frozenset(f"{ix}_{iy}" for ix, iy in cell_indices_within(x, y, radius, size))


def cell_indices_within(x: float, y: float, radius: float, size: float) -> list[tuple[int, int]]:
    """`cells_within` as (floor(x/size), floor(y/size)) index pairs."""
    out = []
    ix0, ix1 = math.floor((x - radius) / size), math.floor((x + radius) / size)
    iy0, iy1 = math.floor((y - radius) / size), math.floor((y + radius) / size)
    r2 = radius * radius
    for ix in range(ix0, ix1 + 1):
        dx = max(ix * size - x, 0.0, x - (ix + 1) * size)
        for iy in range(iy0, iy1 + 1):
            dy = max(iy * size - y, 0.0, y - (iy + 1) * size)
            if dx * dx + dy * dy <= r2:
                out.append((ix, iy))
    return out


@dataclass
class Interest:
    """One UAV's subscribed cells: `update` returns what to declare and what to undeclare.

    `range` is the communication range, `step` the farthest a UAV flies in one tick, `margin`
    (≥ step) how far beyond `range` a fresh subscription reaches, `size` the cell side [m]."""

    range: float
    step: float
    margin: float
    size: float
    cells: frozenset[str] = field(default_factory=frozenset)
    changes: int = 0
    """How many times the subscriptions were changed (the first subscription counts)."""

    def __post_init__(self) -> None:
        if not (self.range > 0 and self.size > 0 and self.margin >= self.step >= 0):
            raise ValueError(
                f"spatial interest needs range > 0, size > 0 and margin ≥ step ≥ 0, got range {self.range},"
                f" size {self.size}, margin {self.margin}, step {self.step}"
            )

    def needed(self, x: float, y: float) -> frozenset[str]:
        """The cells whose states a UAV at (x, y) must hold before it decides."""
        return cells_within(x, y, self.range, self.size)

    def needed_indices(self, x: float, y: float) -> frozenset[tuple[int, int]]:
        """`needed` as cell index pairs (`cell_indices_within`)."""
        return frozenset(cell_indices_within(x, y, self.range, self.size))

    def update(self, x: float, y: float) -> tuple[frozenset[str], frozenset[str]]:
        """At the position just computed: the cells (to declare, to undeclare); both empty while the
        subscriptions still cover the next tick's needs."""
        if self.cells and cells_within(x, y, self.range + self.step, self.size) <= self.cells:
            return frozenset(), frozenset()
        new = cells_within(x, y, self.range + self.margin, self.size)
        added, removed = new - self.cells, self.cells - new
        self.cells = new
        self.changes += 1
        return added, removed


def interest_for(
    range_m: float | None, v_bound: float, dt: float, size: float | None = None, margin: float | None = None
) -> Interest:
    """The spatial interest of a run with communication range `range_m` whose UAVs fly at most
    `v_bound` [m/s] (`zenswarm.messages.Roster`): cells of side `size` (default: the range) and
    a re-subscription margin (default: a tenth of the range, at least one tick's flight)."""
    if range_m is None:
        raise ValueError("spatial interest needs a communication range ([comm] range or --range)")
    step = v_bound * dt
    size = range_m if size is None else size
    margin = max(step, 0.1 * range_m) if margin is None else margin
    if margin < step:
        raise ValueError(f"the cell margin {margin:g} m is less than one tick's flight ({step:g} m)")
    return Interest(range=range_m, step=step, margin=margin, size=size)
