"""Run metrics of docs/spec/model.md §5.3–5.4 from a whole recorded `Trajectory` (metrics.json).

Pure NumPy; no I/O. Units SI (m, s, m/s, rad), world frame of `zenswarm.model` (z up). A UAV is
present at a sample when its position and velocity are finite (NaN rows once its swarm has left).

* `run_metrics(traj)` – the JSON-ready dict written to metrics.json.
* `metrics_dict(...)` – that dict from its parts; `analysis.running_metrics` builds the same dict
  one tick at a time for the live recorder.
* `pair_distances(traj)` / `pair_minima(traj)` – pairwise distances over time for the figures.

The separation figures (minima, violations) are those of `analysis.separation`. Times in the dict
are rounded to 1e−6 s (they are multiples of dt); NaN/inf become None.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from zenswarm.analysis.fitness import (
    F64,
    I64,
    PAIR_PATH_MIN_SAMPLES,
    Bool,
    OrderParameters,
    active_mask,
    fitness_from_order,
    label_codes,
    order_of_samples,
    order_parameters,
    per_sample_pairs,
    time_chunks,
    upper_pair_distances,
)
from zenswarm.analysis.separation import Closest, Separation, trajectory_separation
from zenswarm.params import Params
from zenswarm.trajectory import Trajectory

REVERSAL_FRACTION = 0.2
"""A turn counts for the chatter index (§5.4 e) when it exceeds this fraction of θ_max."""

METRIC_KEYS: tuple[str, ...] = (
    "scenario",
    "engine",
    "n_uavs",
    "steps",
    "t_end_s",
    "all_arrived",
    "safe_distance_m",
    "min_inter_swarm_distance_m",
    "min_inter_swarm_pair",
    "min_inter_swarm_time_s",
    "min_intra_swarm_distance_m",
    "violations",
    "max_turn_rad_per_step",
    "max_abs_pitch_rad",
    "max_speed_deviation_mps",
    "max_path_overhead",
    "max_turn_reversals",
    "xi_col",
    "xi_cor",
    "xi_vel",
    "fitness",
)
"""The required keys of `run_metrics` (it also returns a few extras, see `run_metrics`)."""


# ---------------------------------------------------------------------------------------------------
# shared primitives


def cross(a: F64, b: F64) -> F64:
    """a × b over the last axis (…, 3): `np.cross`'s own operations (a1·b2 − a2·b1, …, the same
    bits) without its dtype copies of both operands and axis moves."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    tmp = np.empty(out.shape[:-1])
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.multiply(a[..., i], b[..., j], out=out[..., k])
        np.multiply(a[..., j], b[..., i], out=tmp)
        out[..., k] -= tmp
    return out


def turn_angle(v_prev: F64, v_next: F64) -> tuple[F64, F64]:
    """Angle between consecutive velocities [rad] as atan2(|u×v|, u·v), and the turn axis u×v; (…, 3) in."""
    axis = cross(v_prev, v_next)
    cross_norm = np.sqrt(np.einsum("...k,...k->...", axis, axis))
    dot = np.einsum("...k,...k->...", v_prev, v_next)
    return np.arctan2(cross_norm, dot), axis


def pitch_angle(v: F64) -> F64:
    """Flight-path angle γ = atan2(v_z, |v_xy|) [rad], (…, 3) → (…)."""
    return np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1]))


def speed(v: F64) -> F64:
    """|v| [m/s], (…, 3) → (…)."""
    sq: F64 = np.einsum("...k,...k->...", v, v)
    return np.sqrt(sq)


def _round_t(t: float) -> float:
    return round(float(t), 6)


def _finite_or_none(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def to_jsonable(x: Any) -> Any:
    """Plain Python containers/scalars: numpy → int/float/bool/list, NaN/inf → None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return _finite_or_none(float(x))
    return x


# ---------------------------------------------------------------------------------------------------
# the metrics dict


@dataclass(frozen=True, slots=True)
class UavKinematics:
    """Per-UAV kinematic summaries, arrays (N,) in the order of `ids` (NaN where undefined): max turn
    per step and max |pitch| [rad], max |speed − v0| [m/s], path length [m], path overhead (A4), reversals."""

    ids: list[str]
    max_turn: F64
    max_abs_pitch: F64
    max_speed_dev: F64
    path_length: F64
    path_overhead: F64
    reversals: I64


def metrics_dict(
    *,
    scenario: str,
    engine: str,
    params: Params,
    n_samples: int,
    t_end: float,
    arrival_time: Mapping[str, float | None],
    sep: Separation,
    kin: UavKinematics,
    order: OrderParameters,
) -> dict[str, Any]:
    """The metrics dict (JSON-ready) of a run of `n_samples` samples up to t_end [s] from its parts."""
    fit = fitness_from_order(order, params)

    def nanmax(x: F64) -> float | None:
        finite = x[np.isfinite(x)]
        return float(finite.max()) if finite.size else None

    def closest_time(c: Closest) -> float | None:
        return _round_t(c.time) if c.pair is not None else None

    per_uav = {
        uid: {
            "max_turn_rad_per_step": float(kin.max_turn[n]),
            "max_abs_pitch_rad": float(kin.max_abs_pitch[n]),
            "max_speed_deviation_mps": float(kin.max_speed_dev[n]),
            "path_length_m": float(kin.path_length[n]),
            "path_overhead": float(kin.path_overhead[n]),
            "turn_reversals": int(kin.reversals[n]),
        }
        for n, uid in enumerate(kin.ids)
    }
    out: dict[str, Any] = {
        "scenario": scenario,
        "engine": engine,
        "n_uavs": len(kin.ids),
        "steps": max(n_samples - 1, 0),
        "t_end_s": _round_t(t_end),
        "all_arrived": bool(arrival_time) and all(v is not None for v in arrival_time.values()),
        "arrival_time_s": {k: None if v is None else _round_t(v) for k, v in sorted(arrival_time.items())},
        "safe_distance_m": float(params.d0),
        "min_inter_swarm_distance_m": sep.inter.distance,
        "min_inter_swarm_pair": list(sep.inter.pair) if sep.inter.pair else None,
        "min_inter_swarm_time_s": closest_time(sep.inter),
        "min_intra_swarm_distance_m": sep.intra.distance,
        "min_intra_swarm_pair": list(sep.intra.pair) if sep.intra.pair else None,
        "min_intra_swarm_time_s": closest_time(sep.intra),
        "min_intra_swarm_distance_all_t_m": sep.intra_all_t.distance,
        "violations": sep.violations,
        "max_turn_rad_per_step": nanmax(kin.max_turn),
        "max_abs_pitch_rad": nanmax(kin.max_abs_pitch),
        "max_speed_deviation_mps": nanmax(kin.max_speed_dev),
        "max_path_overhead": nanmax(kin.path_overhead),
        "max_turn_reversals": int(kin.reversals.max()) if kin.reversals.size else None,
        "mean_turn_reversals": float(kin.reversals.mean()) if kin.reversals.size else None,
        "xi_col": order.xi_col,
        "xi_cor": order.xi_cor,
        "xi_vel": order.xi_vel,
        "fitness": fit.F,
        "fitness_factors": {"F_cor": fit.F_cor, "F_col": fit.F_col, "F_speed": fit.F_speed},
        "per_uav": per_uav,
    }
    result: dict[str, Any] = to_jsonable(out)
    return result


def _kinematics(traj: Trajectory) -> UavKinematics:
    """Per-UAV turn, pitch, speed, path and chatter figures of §5.4 (vectorised over T and N)."""
    p = traj.params
    pos, vel = traj.position, traj.velocity
    n = pos.shape[1]
    present = active_mask(pos, vel)  # (T, N)
    angle, axis = turn_angle(vel[:-1], vel[1:])  # (T-1, N), NaN where either is absent
    with np.errstate(invalid="ignore"):
        thr = REVERSAL_FRACTION * p.theta_max
        flip = np.einsum("tik,tik->ti", axis[1:], axis[:-1]) < 0
        reversals = (flip & (angle[1:] > thr) & (angle[:-1] > thr)).sum(axis=0).astype(np.int64)
    path = np.where(np.isfinite(step := _gap_steps(pos, present)), step, 0.0).sum(axis=0)
    first = np.argmax(present, axis=0)
    last = present.shape[0] - 1 - np.argmax(present[::-1], axis=0)
    cols = np.arange(n)
    p_first, p_last = pos[first, cols], pos[last, cols]
    ever = present.any(axis=0)
    start_gap = speed(p_first - traj.target)
    with np.errstate(invalid="ignore", divide="ignore"):
        overhead = np.where(
            ever & (start_gap > 0), (path + speed(p_last - traj.target)) / start_gap - 1.0, np.nan
        )
    return UavKinematics(
        ids=list(traj.ids),
        max_turn=_colmax(angle),
        max_abs_pitch=_colmax(np.abs(pitch_angle(vel))),
        max_speed_dev=_colmax(np.abs(speed(vel) - p.v0)),
        path_length=np.where(ever, path, np.nan),
        path_overhead=overhead,
        reversals=reversals,
    )


def _gap_steps(pos: F64, present: Bool) -> F64:
    """(T−1, N) distance flown into each sample from the UAV's previous *present* sample [m], NaN
    where it is absent or has no earlier sample. Across a gap (a coasted tick, a lost state) this is
    the chord between the samples either side: exact for a UAV coasting straight, a lower bound
    otherwise, never zero; so a gappy path is never shorter than the straight line from its first to
    its last sample, and the path overhead never negative. Without gaps it is |p(t) − p(t−1)|."""
    n_t, n = present.shape
    seen = np.where(present, np.arange(n_t)[:, None], -1)
    prev = np.maximum.accumulate(seen, axis=0)[:-1]  # (T−1, N): last present sample before t
    cols = np.arange(n)
    back = pos[np.maximum(prev, 0), cols]
    step = speed(pos[1:] - back)
    return np.where(present[1:] & (prev >= 0), step, np.nan)


def _colmax(x: F64) -> F64:
    """Max over axis 0 ignoring NaN; NaN for all-NaN columns."""
    ok = np.isfinite(x)
    return np.where(ok.any(axis=0), np.where(ok, x, -np.inf).max(axis=0, initial=-np.inf), np.nan)


def separation_and_order(traj: Trajectory) -> tuple[Separation, OrderParameters]:
    """`trajectory_separation(traj)` and the run's `order_parameters` (d_col of its params), from
    one computation of the pair distances per block of `time_chunks` (the separation's blocks)."""
    p = traj.params
    n_t, n = traj.position.shape[:2]
    if n_t < PAIR_PATH_MIN_SAMPLES or n < 2:
        order = order_parameters(traj.position, traj.velocity, traj.swarm, d_col=p.d_col)
        return trajectory_separation(traj), order
    codes = label_codes(traj.swarm)
    sep = Separation(p.d0)
    xi = np.full((3, n_t), np.nan)
    for sl in time_chunks(n_t, n):
        pos, vel = traj.position[sl], traj.velocity[sl]
        dist = upper_pair_distances(pos)
        sep.add_pairs(traj.t[sl], dist, codes, traj.ids)
        xi[0, sl], xi[1, sl], xi[2, sl] = per_sample_pairs(dist, pos, vel, codes, p.d_col)
    return sep, order_of_samples(xi[0], xi[1], xi[2])


def run_metrics(traj: Trajectory) -> dict[str, Any]:
    """Metrics of a recorded run (docs/spec/model.md §5.3–5.4, §4), JSON-ready.

    Keys: see `METRIC_KEYS`; extras: `arrival_time_s` (per swarm label), `min_intra_swarm_pair`,
    `min_intra_swarm_time_s`, `min_intra_swarm_distance_all_t_m` (including t < INTRA_SETTLE_S),
    `mean_turn_reversals`, `fitness_factors`, `per_uav` (per-UAV turn, pitch, speed, path figures).
    Inter-swarm quantities use unordered pairs of different labels over every sample; `violations`
    counts pair-samples with d_ij < d0; `min_intra_swarm_distance_m` covers t ≥ INTRA_SETTLE_S = 20 s
    only (`analysis.separation`).
    """
    p = traj.params
    n_t = traj.position.shape[0]
    sep, order = separation_and_order(traj)
    return metrics_dict(
        scenario=traj.scenario,
        engine=traj.engine,
        params=p,
        n_samples=n_t,
        t_end=float(traj.t[-1]) if n_t else math.nan,
        arrival_time=traj.arrival_time,
        sep=sep,
        kin=_kinematics(traj),
        order=order,
    )


# ---------------------------------------------------------------------------------------------------
# pairwise distances for the figures


@dataclass(frozen=True, slots=True)
class PairDistances:
    """Distances of unordered pairs over time: `distance` (T, P) [m], NaN where either UAV is absent."""

    t: F64  # (T,) s
    distance: NDArray[np.floating[Any]]  # (T, P) m, float64 unless asked otherwise
    i: I64  # (P,) index into ids, i < j
    j: I64  # (P,)
    ids: list[tuple[str, str]]  # (P,) the id pair
    labels: list[tuple[str, str]]  # (P,) the swarm labels of the pair
    inter: Bool  # (P,) True for pairs of different swarms


def all_pairs(n: int) -> tuple[I64, I64]:
    """Every unordered pair (i < j) of n UAVs, row-major."""
    i, j = np.triu_indices(n, 1)
    return i.astype(np.int64), j.astype(np.int64)


def pair_minima(traj: Trajectory) -> tuple[I64, I64, F64]:
    """Every unordered pair (i, j) and its minimum distance over the run [m] (inf if never both present).

    Streams over time, memory O(N² · chunk)."""
    n_t, n = traj.position.shape[:2]
    i, j = all_pairs(n)
    best = np.full(i.size, np.inf)
    for sl in time_chunks(n_t, n):
        d = upper_pair_distances(traj.position[sl])  # (P, Tc), pairs in all_pairs order
        best = np.minimum(best, np.where(np.isfinite(d), d, np.inf).min(axis=1, initial=np.inf))
    return i, j, best


def pair_distances(
    traj: Trajectory, pairs: tuple[I64, I64] | None = None, *, dtype: type[np.floating[Any]] = np.float64
) -> PairDistances:
    """Distances over time of `pairs` (default: all N(N−1)/2) as (T, P); pick pairs for large N.

    Memory is T·P values of `dtype` (use `pair_minima` to choose the closest pairs first)."""
    i, j = pairs if pairs is not None else all_pairs(traj.position.shape[1])
    i, j = np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64)
    n_t = traj.position.shape[0]
    out = np.empty((n_t, i.size), dtype=dtype)
    per = max(1, 4_000_000 // max(1, 3 * i.size))
    for a in range(0, n_t, per):
        pos = traj.position[a : a + per]
        out[a : a + per] = speed(pos[:, j] - pos[:, i])
    sw = traj.swarm
    return PairDistances(
        t=traj.t,
        distance=out,
        i=i,
        j=j,
        ids=[(traj.ids[a], traj.ids[b]) for a, b in zip(i, j, strict=True)],
        labels=[(sw[a], sw[b]) for a, b in zip(i, j, strict=True)],
        inter=np.array([sw[a] != sw[b] for a, b in zip(i, j, strict=True)], dtype=np.bool_),
    )
