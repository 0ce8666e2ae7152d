"""Run metrics of model.md §5.3–5.4 from a recorded `Trajectory`, batch and incremental.

Pure NumPy; no I/O. Units SI (m, s, m/s, rad), world frame of `zenswarm.model` (z up). A UAV is
present at a sample when its position and velocity are finite (NaN rows once its swarm has left).

* `run_metrics(traj)` – the JSON-ready dict written to metrics.json.
* `RunningMetrics` – the same numbers fed one tick at a time (live recorder); `.snapshot()` returns
  a dict with the same keys, equal to `run_metrics` on the same data once the run is complete.
* `pair_distances(traj)` / `pair_minima(traj)` – pairwise distances over time for the figures.

The separation figures (minima, violations) are those of `analysis.separation`. Times in the dict
are rounded to 1e−6 s (they are multiples of dt); NaN/inf become None.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from zenswarm.analysis.fitness import (
    F64,
    I64,
    Bool,
    ExactSum,
    OrderParameters,
    active_mask,
    fitness_from_order,
    label_codes,
    order_parameters,
    pair_distance_matrix,
    per_sample_coded,
    time_chunks,
)
from zenswarm.analysis.separation import Closest, Separation, trajectory_separation
from zenswarm.model import canonical_order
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


def turn_angle(v_prev: F64, v_next: F64) -> tuple[F64, F64]:
    """Angle between consecutive velocities [rad] as atan2(|u×v|, u·v), and the turn axis u×v; (…, 3) in."""
    axis = np.cross(v_prev, v_next)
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
class _PerUav:
    """Per-UAV kinematic summaries, arrays (N,) in the order of `ids` (NaN where undefined)."""

    ids: list[str]
    max_turn: F64
    max_abs_pitch: F64
    max_speed_dev: F64
    path_length: F64
    path_overhead: F64
    reversals: I64


def _assemble(
    *,
    scenario: str,
    engine: str,
    params: Params,
    n_samples: int,
    t_end: float,
    arrival_time: Mapping[str, float | None],
    sep: Separation,
    kin: _PerUav,
    order: OrderParameters,
) -> dict[str, Any]:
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


def _kinematics(traj: Trajectory) -> _PerUav:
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
    step = speed(pos[1:] - pos[:-1])
    path = np.where(np.isfinite(step), step, 0.0).sum(axis=0)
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
    return _PerUav(
        ids=list(traj.ids),
        max_turn=_colmax(angle),
        max_abs_pitch=_colmax(np.abs(pitch_angle(vel))),
        max_speed_dev=_colmax(np.abs(speed(vel) - p.v0)),
        path_length=np.where(ever, path, np.nan),
        path_overhead=overhead,
        reversals=reversals,
    )


def _colmax(x: F64) -> F64:
    """Max over axis 0 ignoring NaN; NaN for all-NaN columns."""
    ok = np.isfinite(x)
    return np.where(ok.any(axis=0), np.where(ok, x, -np.inf).max(axis=0, initial=-np.inf), np.nan)


def run_metrics(traj: Trajectory) -> dict[str, Any]:
    """Metrics of a recorded run (model.md §5.3–5.4, §4), JSON-ready.

    Keys: see `METRIC_KEYS`; extras: `arrival_time_s` (per swarm label), `min_intra_swarm_pair`,
    `min_intra_swarm_time_s`, `min_intra_swarm_distance_all_t_m` (including t < INTRA_SETTLE_S),
    `mean_turn_reversals`, `fitness_factors`, `per_uav` (per-UAV turn, pitch, speed, path figures).
    Inter-swarm quantities use unordered pairs of different labels over every sample; `violations`
    counts pair-samples with d_ij < d0; `min_intra_swarm_distance_m` covers t ≥ INTRA_SETTLE_S = 20 s
    only (`analysis.separation`).
    """
    p = traj.params
    n_t = traj.position.shape[0]
    order = order_parameters(traj.position, traj.velocity, traj.swarm, d_col=p.d_col)
    return _assemble(
        scenario=traj.scenario,
        engine=traj.engine,
        params=p,
        n_samples=n_t,
        t_end=float(traj.t[-1]) if n_t else math.nan,
        arrival_time=traj.arrival_time,
        sep=trajectory_separation(traj),
        kin=_kinematics(traj),
        order=order,
    )


# ---------------------------------------------------------------------------------------------------
# incremental variant

_Members = tuple[list[int], list[str], I64, I64]


class RunningMetrics:
    """Run metrics fed one tick at a time (a live recorder); `.snapshot()` is `run_metrics`-shaped.

    Each `update` gives the present UAVs of one sample (any order; sorted canonically inside). A UAV
    missing from a tick is treated as a NaN row of a `Trajectory`: turns and path segments are only
    formed between consecutive ticks. Targets (per UAV id, m) are needed for the path overhead.
    Cost per tick is O(M²) for M present UAVs; memory is O(number of UAVs seen).
    """

    def __init__(
        self,
        params: Params,
        *,
        scenario: str = "",
        engine: str = "",
        targets: Mapping[str, ArrayLike] | None = None,
        labels: Sequence[str] = (),
    ) -> None:
        self.params = params
        self.scenario = scenario
        self.engine = engine
        self._targets = {k: np.asarray(v, dtype=np.float64).reshape(3) for k, v in (targets or {}).items()}
        self._arrival: dict[str, float | None] = dict.fromkeys(labels)
        self._sep = Separation(params.d0)
        self._tick = -1
        self._t_last = math.nan
        self._slot: dict[str, int] = {}
        self._ids: list[str] = []
        cap = 8
        self._first_pos = np.full((cap, 3), np.nan)
        self._last_pos = np.full((cap, 3), np.nan)
        self._last_vel = np.full((cap, 3), np.nan)
        self._last_axis = np.full((cap, 3), np.nan)
        self._last_angle = np.full(cap, np.nan)
        self._last_tick = np.full(cap, -10, dtype=np.int64)
        self._last_turn_tick = np.full(cap, -10, dtype=np.int64)
        self._path = np.zeros(cap)
        self._max_turn = np.full(cap, np.nan)
        self._max_pitch = np.full(cap, np.nan)
        self._max_dev = np.full(cap, np.nan)
        self._reversals = np.zeros(cap, dtype=np.int64)
        self._order_sum = (ExactSum(), ExactSum(), ExactSum())
        self._order_n = [0, 0, 0]
        # (ids, labels) as given -> (canonical order, ordered ids, label codes, slots)
        self._members: dict[tuple[tuple[str, ...], tuple[str, ...]], _Members] = {}

    def _slots(self, ids: Sequence[str]) -> I64:
        for uid in ids:
            if uid not in self._slot:
                self._slot[uid] = len(self._ids)
                self._ids.append(uid)
        need = len(self._ids)
        if need > len(self._path):
            self._grow(max(need, 2 * len(self._path)))
        return np.array([self._slot[u] for u in ids], dtype=np.int64)

    def _grow(self, cap: int) -> None:
        def pad(a: Any, fill: float | int) -> Any:
            out = np.full((cap, *a.shape[1:]), fill, dtype=a.dtype)
            out[: len(a)] = a
            return out

        self._first_pos, self._last_pos = pad(self._first_pos, np.nan), pad(self._last_pos, np.nan)
        self._last_vel, self._last_axis = pad(self._last_vel, np.nan), pad(self._last_axis, np.nan)
        self._last_angle = pad(self._last_angle, np.nan)
        self._last_tick, self._last_turn_tick = pad(self._last_tick, -10), pad(self._last_turn_tick, -10)
        self._path = pad(self._path, 0.0)
        self._max_turn, self._max_pitch = pad(self._max_turn, np.nan), pad(self._max_pitch, np.nan)
        self._max_dev, self._reversals = pad(self._max_dev, np.nan), pad(self._reversals, 0)

    def record_arrival(self, label: str, t: float | None) -> None:
        """Swarm `label` arrived at time t [s] (None: known label, not arrived)."""
        self._arrival[label] = t

    def update(
        self, t: float, ids: Sequence[str], swarm: Sequence[str], position: ArrayLike, velocity: ArrayLike
    ) -> None:
        """A sample at time t [s]: ids (M,), labels (M,), positions (M, 3) m, velocities (M, 3) m/s."""
        pos = np.asarray(position, dtype=np.float64).reshape(1, -1, 3)
        vel = np.asarray(velocity, dtype=np.float64).reshape(1, -1, 3)
        self.update_many(np.array([float(t)]), ids, swarm, pos, vel)

    def update_many(
        self, t: ArrayLike, ids: Sequence[str], swarm: Sequence[str], position: ArrayLike, velocity: ArrayLike
    ) -> None:
        """K consecutive samples of the same UAVs: times t (K,) s, ids (M,), labels (M,), positions
        and velocities (K, M, 3). Equal to K `update` calls; separation and order parameters are
        computed for the K samples at once (a live recorder batches the ticks between publications)."""
        ts = np.asarray(t, dtype=np.float64).reshape(-1)
        pos = np.asarray(position, dtype=np.float64).reshape(len(ts), -1, 3)
        vel = np.asarray(velocity, dtype=np.float64).reshape(len(ts), -1, 3)
        if not (len(ids) == len(swarm) == pos.shape[1] == vel.shape[1]):
            raise ValueError("ids, swarm, position and velocity must have the same length")
        if not len(ts):
            return
        member = (tuple(ids), tuple(swarm))
        cached = self._members.get(member)
        if cached is None:  # the membership changes rarely: order and code it once per distinct set
            order = canonical_order(list(ids))
            ordered = [ids[k] for k in order]
            labels = [swarm[k] for k in order]
            for lab in labels:
                self._arrival.setdefault(lab, None)
            codes = label_codes(np.asarray(labels, dtype=str)) if labels else np.zeros(0, dtype=np.int64)
            cached = self._members[member] = (order, ordered, codes, self._slots(ordered))
        order, ids, codes, s = cached
        pos, vel = pos[:, order], vel[:, order]

        # separation and order parameters (same code paths as run_metrics)
        self._sep.add(ts, pos, codes, ids)
        if len(ids):
            xi = per_sample_coded(pos, vel, codes, self.params.d_col)
            for n in range(len(ts)):
                for q in range(3):
                    x = float(xi[q][n])
                    if math.isfinite(x):
                        self._order_sum[q].add(x)
                        self._order_n[q] += 1
        self._kinematics(self._tick + 1, s, pos, vel)
        self._tick += len(ts)
        self._t_last = float(ts[-1])

    def _kinematics(self, k0: int, s: I64, pos: F64, vel: F64) -> None:
        """Turns, path, pitch and speed of samples k0 … k0+K−1 of UAV slots s, positions and
        velocities (K, M, 3). A UAV's first sample continues its last one only if that was k0−1;
        later samples always continue the one before. The path adds its steps in sample order
        (`cumsum`) and maxima are order-free, so any batching gives the same figures."""
        last = self._last_tick[s]
        first = last == -10
        self._first_pos[s[first]] = pos[0][first]
        cont = last == k0 - 1  # (M,): sample k0 continues the stored one
        prev_vel = np.where(cont[:, None], self._last_vel[s], np.nan)  # NaN: no turn into k0
        angle, axis = turn_angle(np.concatenate((prev_vel[None], vel[:-1])), vel)  # (K, M)
        self._max_turn[s] = np.fmax(self._max_turn[s], np.fmax.reduce(angle, axis=0))
        step0 = np.where(cont, speed(pos[0] - self._last_pos[s]), 0.0)
        steps = np.concatenate((step0[None], speed(pos[1:] - pos[:-1])))
        self._path[s] = np.cumsum(np.concatenate((self._path[s][None], steps)), axis=0)[-1]
        thr = REVERSAL_FRACTION * self.params.theta_max
        axes = np.concatenate((self._last_axis[s][None], axis))
        angles = np.concatenate((self._last_angle[s][None], angle))
        prev_ok = np.ones(angle.shape, dtype=np.bool_)  # a turn into k0 follows one into k0−1?
        prev_ok[0] = self._last_turn_tick[s] == k0 - 1
        with np.errstate(invalid="ignore"):
            flip = np.einsum("tik,tik->ti", axes[1:], axes[:-1]) < 0
            rev = prev_ok & flip & (angles[1:] > thr) & (angles[:-1] > thr)
        self._reversals[s] += rev.sum(axis=0)
        k_last = k0 + len(angle) - 1
        # a UAV whose sample k0 starts afresh (NaN turn) stores a NaN turn: no reversal can follow it
        self._last_axis[s], self._last_angle[s], self._last_turn_tick[s] = axis[-1], angle[-1], k_last
        self._max_pitch[s] = np.fmax(self._max_pitch[s], np.fmax.reduce(np.abs(pitch_angle(vel)), axis=0))
        self._max_dev[s] = np.fmax(
            self._max_dev[s], np.fmax.reduce(np.abs(speed(vel) - self.params.v0), axis=0)
        )
        self._last_pos[s], self._last_vel[s], self._last_tick[s] = pos[-1], vel[-1], k_last

    def snapshot(self) -> dict[str, Any]:
        """The metrics so far, with the keys of `run_metrics` (the run may still be going)."""
        m = len(self._ids)
        target = np.array([self._targets.get(u, np.full(3, np.nan)) for u in self._ids]).reshape(m, 3)
        path = self._path[:m]
        start_gap = speed(self._first_pos[:m] - target)
        with np.errstate(invalid="ignore", divide="ignore"):
            overhead = np.where(
                start_gap > 0, (path + speed(self._last_pos[:m] - target)) / start_gap - 1.0, np.nan
            )
        order = [canonical_order(self._ids)] if m else [[]]
        idx = np.asarray(order[0], dtype=np.int64)
        kin = _PerUav(
            ids=[self._ids[i] for i in idx],
            max_turn=self._max_turn[:m][idx],
            max_abs_pitch=self._max_pitch[:m][idx],
            max_speed_dev=self._max_dev[:m][idx],
            path_length=path[idx],
            path_overhead=overhead[idx],
            reversals=self._reversals[:m][idx],
        )
        mean = [
            acc.value / n if n else math.nan for acc, n in zip(self._order_sum, self._order_n, strict=True)
        ]
        xi = OrderParameters(mean[0] if self._order_n[0] else 0.0, mean[1], mean[2])
        return _assemble(
            scenario=self.scenario,
            engine=self.engine,
            params=self.params,
            n_samples=self._tick + 1,
            t_end=self._t_last,
            arrival_time=self._arrival,
            sep=self._sep,
            kin=kin,
            order=xi,
        )


def running_metrics_of(traj: Trajectory, batch: int = 1) -> RunningMetrics:
    """Replay a `Trajectory` into a `RunningMetrics` (tests, reference for recorders): tick by tick,
    or `batch` consecutive ticks with the same UAVs present per `update_many`."""
    rm = RunningMetrics(
        traj.params,
        scenario=traj.scenario,
        engine=traj.engine,
        targets={u: traj.target[n] for n, u in enumerate(traj.ids)},
        labels=sorted(set(traj.swarm)),
    )
    present = active_mask(traj.position, traj.velocity)
    k = 0
    while k < len(traj.t):
        end = k + 1
        while end < min(len(traj.t), k + batch) and (present[end] == present[k]).all():
            end += 1
        a = np.flatnonzero(present[k])
        rm.update_many(
            traj.t[k:end],
            [traj.ids[n] for n in a],
            [traj.swarm[n] for n in a],
            traj.position[k:end][:, a],
            traj.velocity[k:end][:, a],
        )
        k = end
    for label, t_arr in traj.arrival_time.items():
        rm.record_arrival(label, t_arr)
    return rm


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
        d = pair_distance_matrix(traj.position[sl])[:, i, j]
        best = np.minimum(best, np.where(np.isfinite(d), d, np.inf).min(axis=0, initial=np.inf))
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
