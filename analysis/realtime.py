"""How a realtime run went: the rate it delivered and how fresh its decisions were.

Pure NumPy over a recording (`analysis.recorder.read_log`): the messages in arrival order, each with
the wall time (monotonic s) of the recorder's batch it came in, and the UAVs' `UavStats`. The
result is the `realtime` section of metrics.json (`realtime_section`) and the series of the
figure `realtime.png` (`RealtimeSeries`). Definitions:

* achieved rate: sim seconds per wall second of the clock's ticks as they reached the recorder,
  from the first tick to the last; `worst_window_rate`: the lowest over any `WINDOW_S` of wall
  time inside the run (the whole run if shorter);
* a stale decision is one a UAV made with at least one peer state older than the previous tick
  (dead-reckoned); their ages are in ticks (nearest-rank median and p95, max);
* a coasted tick is one a UAV flew straight through without deciding (it fell behind the clock);
* a late state is a state of tick k that reached the recorder after the clock's tick k+1 did;
* a missed tick is a tick the clock sent before every live UAV had published the previous one
  (one `Lagging` message each; never more than the run's ticks);
* missing states: the UAV-ticks, between a UAV's first and last sample, with no state (coasted or
  lost), as a share of those UAV-ticks.

The run is `overloaded` when it achieved less than `RATE_FLOOR` of the requested rate, or more
than `STALE_CEILING` of its decisions were stale, or more than `COAST_CEILING` of its UAV-ticks
were coasted (docs/architecture.md, "Clock modes").
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from zenswarm.analysis.fitness import F64, active_mask
from zenswarm.analysis.metrics import to_jsonable
from zenswarm.messages import Lagging, Message, Start, Tick, UavState, UavStats
from zenswarm.trajectory import Trajectory

RATE_FLOOR = 0.9
"""Overloaded below this fraction of the requested rate (overall)."""
STALE_CEILING = 0.05
"""Overloaded when more than this share of the decisions used a dead-reckoned peer state."""
COAST_CEILING = 0.05
"""Overloaded when more than this share of the UAV-ticks were coasted (not decided)."""
WINDOW_S = 5.0
"""Wall seconds of the window of `worst_window_rate`."""


@dataclass(frozen=True, slots=True)
class RealtimeSeries:
    """Over sim time [s]: the achieved rate (sim s per wall s) in wall windows of at least 1 s
    (`t_rate`: the sim times at their n+1 edges, `rate`: n values), and the share of stale decisions
    and of coasted UAV-ticks in bins of sim time (`t_share`: the bin centres)."""

    requested_rate: float | None
    t_rate: F64
    rate: F64
    t_share: F64
    stale_share: F64
    coasted_share: F64
    overloaded: bool


def _nearest_rank(ages: Counter[int], q: float) -> int | None:
    """The q-quantile (0 < q <= 1) of the ages counted in `ages`, nearest rank."""
    total = sum(ages.values())
    if not total:
        return None
    need, seen = math.ceil(q * total), 0
    for age in sorted(ages):
        seen += ages[age]
        if seen >= need:
            return age
    return max(ages)


def _last_stats(messages: Sequence[Message]) -> dict[str, UavStats]:
    last: dict[str, UavStats] = {}
    for m in messages:
        if isinstance(m, UavStats) and (m.sender not in last or m.seq > last[m.sender].seq):
            last[m.sender] = m
    return last


def _missing_share(traj: Trajectory) -> float | None:
    present = active_mask(traj.position, traj.velocity)  # (T, N)
    if not present.any():
        return None
    t = np.arange(present.shape[0])[:, None]
    first = np.where(present.any(axis=0), np.argmax(present, axis=0), present.shape[0])
    last = present.shape[0] - 1 - np.argmax(present[::-1], axis=0)
    inside = (t >= first) & (t <= last)
    return float((inside & ~present).sum() / inside.sum())


def _rates(
    tick: np.ndarray[Any, np.dtype[np.int64]], wall: F64, dt: float
) -> tuple[float | None, float | None, F64, F64]:
    """Overall and worst-window achieved rate, and the rate over short wall windows (the sim times
    at the windows' edges (n+1), the rate in each (n))."""
    ok = np.isfinite(wall)
    tick, wall = tick[ok], wall[ok]
    empty = np.zeros(0)
    if len(tick) < 2 or wall[-1] <= wall[0]:
        return None, None, empty, empty
    span = float(wall[-1] - wall[0])
    overall = float((tick[-1] - tick[0]) * dt / span)

    def progress(w: F64) -> F64:
        """The newest tick that had arrived by wall time w."""
        idx = np.searchsorted(wall, w, side="right") - 1
        return np.asarray(tick[np.maximum(idx, 0)], dtype=np.float64)

    if span <= WINDOW_S:
        worst = overall
    else:
        starts = wall[wall <= wall[-1] - WINDOW_S]
        worst = float(((progress(starts + WINDOW_S) - progress(starts)) * dt / WINDOW_S).min())
    # windows of at least 1 s: the recorder takes what arrived every 20 ms or, starved, less often
    win = max(1.0, span / 40)
    edges = wall[0] + np.arange(max(1, int(span / win)) + 1) * win
    done = progress(edges)
    return overall, worst, done * dt, np.diff(done) * dt / win


def _share_series(messages: Sequence[Message], n_ticks: int) -> tuple[F64, F64, F64]:
    """Per sim-time bin: (bin centre [s], stale decision share, coasted share) from the periodic
    `UavStats` (each UAV's increments between two of its messages, binned by the later one)."""
    step = max(1, math.ceil(n_ticks / 40 / 20)) * 20  # ≈ 40 bins, whole multiples of STATS_EVERY
    n_bins = n_ticks // step + 1
    dec, stale, coast = np.zeros(n_bins), np.zeros(n_bins), np.zeros(n_bins)
    prev: dict[str, UavStats] = {}
    for m in messages:
        if not isinstance(m, UavStats):
            continue
        p = prev.get(m.sender)
        b = min(m.tick // step, n_bins - 1)
        dec[b] += m.decisions - (p.decisions if p else 0)
        stale[b] += m.stale_decisions - (p.stale_decisions if p else 0)
        coast[b] += m.coasted - (p.coasted if p else 0)
        prev[m.sender] = m
    with np.errstate(invalid="ignore", divide="ignore"):
        stale_share = np.where(dec > 0, stale / dec, np.nan).astype(np.float64)
        coasted_share = np.where(dec + coast > 0, coast / (dec + coast), np.nan).astype(np.float64)
    return (np.arange(n_bins, dtype=np.float64) + 0.5) * step, stale_share, coasted_share


def realtime_section(
    messages: Sequence[Message], received: Sequence[float], traj: Trajectory
) -> tuple[dict[str, Any], RealtimeSeries]:
    """The `realtime` section of metrics.json and the figure's series, from a recording's messages
    (arrival order) and their arrival wall times [s] (NaN where unknown)."""
    dt = traj.params.dt
    start = next((m for m in messages if isinstance(m, Start)), None)
    requested = start.dt / start.period if start is not None and start.period > 0 else None
    ticks = [(m.tick, w) for m, w in zip(messages, received, strict=True) if isinstance(m, Tick)]
    tick_arr = np.array([k for k, _ in ticks], dtype=np.int64)
    wall = np.array([w for _, w in ticks], dtype=np.float64)
    overall, worst, t_rate, rate = _rates(tick_arr, wall, dt)
    n_ticks = int(tick_arr.max()) if len(tick_arr) else 0

    # late states: a state of tick k that came after the clock's tick k+1
    newest_tick, late, late_max, n_states = 0, 0, 0, 0
    lagging: Counter[str] = Counter()
    missed = 0
    for m in messages:
        if isinstance(m, Tick):
            newest_tick = max(newest_tick, m.tick)
        elif isinstance(m, UavState):
            n_states += 1
            behind = newest_tick - m.tick
            if behind >= 1:
                late += 1
                late_max = max(late_max, behind)
        elif isinstance(m, Lagging):
            missed += 1
            lagging.update(m.uav_ids)

    stats = _last_stats(messages)
    decisions = sum(s.decisions for s in stats.values())
    stale = sum(s.stale_decisions for s in stats.values())
    coasted = sum(s.coasted for s in stats.values())
    ages: Counter[int] = Counter()
    for s in stats.values():
        ages.update(s.stale_ages)
    stale_share = stale / decisions if decisions else None
    coasted_share = coasted / (decisions + coasted) if decisions + coasted else None

    reasons = []
    if requested is not None and overall is not None and overall < RATE_FLOOR * requested:
        reasons.append(f"achieved rate {overall:.3g} < {RATE_FLOOR:.0%} of the requested {requested:.3g}")
    if stale_share is not None and stale_share > STALE_CEILING:
        reasons.append(f"{stale_share:.1%} of decisions stale (> {STALE_CEILING:.0%})")
    if coasted_share is not None and coasted_share > COAST_CEILING:
        reasons.append(f"{coasted_share:.1%} of UAV-ticks coasted (> {COAST_CEILING:.0%})")
    section = {
        "requested_rate": requested,
        "achieved_rate": overall,
        "worst_window_rate": worst,
        "window_s": WINDOW_S,
        "wall_s": float(wall[-1] - wall[0]) if len(wall) > 1 and np.isfinite(wall[[0, -1]]).all() else None,
        "ticks": n_ticks,
        "decisions": decisions,
        "stale_decisions": stale,
        "stale_decision_share": stale_share,
        "stale_state_age_ticks": {
            "median": _nearest_rank(ages, 0.5),
            "p95": _nearest_rank(ages, 0.95),
            "max": max(ages) if ages else None,
        },
        "coasted_ticks": coasted,
        "coasted_share": coasted_share,
        "late_states": late,
        "late_state_share": late / n_states if n_states else None,
        "late_state_max_ticks": late_max,
        "missed_ticks": missed,
        "missed_tick_share": missed / n_ticks if n_ticks else None,
        "missing_state_share": _missing_share(traj),
        "uavs_reporting": len(stats),
        "per_uav": {
            u: {
                "decisions": s.decisions,
                "stale_decisions": s.stale_decisions,
                "coasted_ticks": s.coasted,
                "lagging_ticks": lagging[u],
            }
            for u, s in sorted(stats.items())
        },
        "thresholds": {
            "rate_floor": RATE_FLOOR,
            "stale_ceiling": STALE_CEILING,
            "coast_ceiling": COAST_CEILING,
        },
        "overloaded": bool(reasons),
        "overload_reasons": reasons,
    }
    t_share, s_share, c_share = _share_series(messages, n_ticks)
    series = RealtimeSeries(requested, t_rate, rate, t_share * dt, s_share, c_share, bool(reasons))
    return to_jsonable(section), series
