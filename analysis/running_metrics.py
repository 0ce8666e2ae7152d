"""Running metrics: the run metrics of `analysis.metrics` fed one tick at a time (the live recorder).

Pure NumPy; no I/O; units as `analysis.metrics` (SI, world frame, z up). `RunningMetrics.snapshot()`
returns the dict of `run_metrics`, equal to it on the same data once the run is complete;
`running_metrics_of(traj)` replays a `Trajectory` (tests, the reference for recorders). Separation
figures come from `analysis.separation`, like those of the whole-run metrics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from zenswarm.analysis.fitness import (
    F64,
    I64,
    ExactSum,
    OrderParameters,
    active_mask,
    label_codes,
    per_sample_coded,
    per_sample_pairs,
    time_chunks,
    upper_pair_distances,
)
from zenswarm.analysis.metrics import (
    REVERSAL_FRACTION,
    UavKinematics,
    metrics_dict,
    pitch_angle,
    speed,
    turn_angle,
)
from zenswarm.analysis.separation import Separation
from zenswarm.model import canonical_order
from zenswarm.params import Params
from zenswarm.trajectory import Trajectory

_Members = tuple[list[int], list[str], I64, I64]
"""Per distinct (ids, labels) of an update: canonical order, ordered ids, label codes, slots."""
PAIR_PATH_MIN_UAVS = 100
"""From this many UAVs a tick's pair distances are computed once for the separation and the order
parameters (`per_sample_pairs`, the same bits as the dense path, whose (N, N) arrays cost twice
as much at 1000 UAVs)."""
MAX_MEMBERSHIPS = 256
"""Cached memberships; beyond this the cache starts over (a realtime run whose missing states
vary tick by tick must not grow it with the ticks)."""


class RunningMetrics:
    """Run metrics fed one tick at a time (a live recorder); `.snapshot()` is `run_metrics`-shaped.

    Each `update` gives the present UAVs of one sample (any order; sorted canonically inside). A UAV
    missing from a tick is treated as a NaN row of a `Trajectory`: turns are only formed between
    consecutive ticks, path segments between a UAV's consecutive samples (the chord across a gap).
    Targets (per UAV id, m) are needed for the path overhead.
    Cost per tick is O(M²) for M present UAVs; memory is O(number of UAVs seen), whatever the
    number of ticks.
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
            if len(self._members) >= MAX_MEMBERSHIPS:
                self._members.clear()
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
        xi: tuple[F64, F64, F64] | None = None
        if len(ids) >= PAIR_PATH_MIN_UAVS:  # the pair distances once, for both (`separation_and_order`)
            xi = (np.full(len(ts), np.nan), np.full(len(ts), np.nan), np.full(len(ts), np.nan))
            for sl in time_chunks(len(ts), len(ids)):
                dist = upper_pair_distances(pos[sl])
                self._sep.add_pairs(ts[sl], dist, codes, ids)
                parts = per_sample_pairs(dist, pos[sl], vel[sl], codes, self.params.d_col)
                for out, part in zip(xi, parts, strict=True):
                    out[sl] = part
        else:
            self._sep.add(ts, pos, codes, ids)
            if len(ids):
                xi = per_sample_coded(pos, vel, codes, self.params.d_col)
        if xi is not None:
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
        # a UAV back after a gap (coasted ticks, lost states) flew at least the chord across it
        step0 = np.where(first, 0.0, speed(pos[0] - self._last_pos[s]))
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
        kin = UavKinematics(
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
        return metrics_dict(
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
