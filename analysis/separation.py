"""Separation of a run: the one definition of the inter- and intra-swarm minima and violations.

Pure NumPy. Positions in m, times in s. Pairs are unordered (i < j in the order of the ids given);
d_ij = |p_j − p_i| as `analysis.fitness.pair_distance_matrix` (elementwise, so bit-identical
whatever else is in the batch), computed per unordered pair by `upper_pair_distances` (pair-major,
(P, T)). A pair counts at a sample when both positions are finite (a UAV's rows are NaN once its
swarm has left).

* **inter-swarm** (acceptance A1, docs/spec/model.md §5.3): pairs of different labels, every sample. Minimum
  distance (with its pair and time); `violations`: pair-samples with d_ij < d0; `violating_pairs`:
  the distinct pairs that ever came closer than d0; `penalty`: Σ (d0 − d_ij)/d0 over the violations.
* **intra-swarm** (acceptance A2): pairs of the same label at samples t ≥ INTRA_SETTLE_S (after
  self-organisation; a scenario may start a swarm closer than d0). The same figures, and the
  minimum over every sample for reference.

Used by the run metrics (metrics.json), the running metrics of the recorder, the battery table and
the optimiser's objective; the optimiser's batched scorer (`zenswarm.optimize.batched_scoring`) is a
fused copy of these reductions, tested bit-equal to this module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from zenswarm.analysis.fitness import (
    F64,
    I64,
    Bool,
    label_codes,
    time_chunks,
    upper_pair_distances,
    upper_pairs,
)
from zenswarm.trajectory import Trajectory

INTRA_SETTLE_S = 20.0
"""Acceptance A2 counts same-swarm distances from this time on [s] (after self-organisation)."""
_T_TOL_S = 1e-9
"""Times are multiples of dt: a sample within this of INTRA_SETTLE_S counts as settled [s]."""


def settled(t: F64, settle_s: float = INTRA_SETTLE_S) -> Bool:
    """True for the samples t [s] at which intra-swarm pairs count (t ≥ settle_s)."""
    return np.asarray(t >= settle_s - _T_TOL_S, dtype=np.bool_)


def intrusion_penalty(close: F64, d0: float) -> float:
    """Σ (d0 − d)/d0 of the distances `close` [m] below d0 (1-D, in (sample, pair) order); ≥ 0.

    NumPy's summation of that one array: callers pass the same blocks to get the same bits."""
    return float(((d0 - close) / d0).sum())


def _rows(x: F64, keep: Bool) -> F64:
    """x[keep] along the first axis, without a copy when every row is kept."""
    return x if keep.all() else x[keep]


@dataclass(frozen=True, slots=True)
class Safety:
    """Violations (pair-samples with d_ij < d0), penalty Σ (d0 − d_ij)/d0 over them (0 iff none,
    dimensionless), and the smallest distance min_distance [m] (inf without a pair to measure)."""

    violations: int
    penalty: float
    min_distance: float


@dataclass(slots=True)
class Closest:
    """The smallest distance seen [m], its time [s] and pair (ids); inf/NaN/None before any pair."""

    distance: float = math.inf
    time: float = math.nan
    pair: tuple[str, str] | None = None

    def offer(self, dist: F64, t: F64, ia: I64, ja: I64, ids: Sequence[str]) -> None:
        """dist (P, Tc), pair-major, NaN for absent pairs; keeps the first strict minimum in (t, pair)
        order (the earliest sample holding the smallest distance, and its first pair)."""
        if dist.size == 0:
            return
        per_t = np.fmin.reduce(dist, axis=0)  # NaN only where every pair is absent
        row = int(np.argmin(np.where(np.isnan(per_t), np.inf, per_t)))
        d = float(per_t[row])
        if d < self.distance:  # NaN compares False
            at = dist[:, row]
            col = int(np.argmin(np.where(np.isnan(at), np.inf, at)))
            self.distance, self.time = d, float(t[row])
            self.pair = (ids[int(ia[col])], ids[int(ja[col])])


@dataclass(slots=True)
class Separation:
    """Inter- and intra-swarm separation, accumulated over consecutive blocks of samples (`add`).

    Minima, counts and pairs do not depend on the blocking; each penalty is summed per block (as
    `intrusion_penalty`), so `trajectory_separation` feeds the `time_chunks` of analysis.fitness.
    """

    d0: float
    """Safe distance [m]."""
    settle_s: float = INTRA_SETTLE_S
    inter: Closest = field(default_factory=Closest)
    intra: Closest = field(default_factory=Closest)
    """Same-swarm pairs at t ≥ settle_s."""
    intra_all_t: Closest = field(default_factory=Closest)
    """Same-swarm pairs at every t."""
    violations: int = 0
    """Inter-swarm pair-samples with d_ij < d0."""
    violating_pairs: set[tuple[str, str]] = field(default_factory=set)
    """Distinct inter-swarm pairs (ids) that ever had d_ij < d0."""
    penalty: float = 0.0
    """Inter-swarm Σ (d0 − d_ij)/d0 over the violations."""
    intra_violations: int = 0
    """Same-swarm pair-samples with d_ij < d0 at t ≥ settle_s."""
    intra_penalty: float = 0.0
    """Same-swarm Σ (d0 − d_ij)/d0 over those."""

    def add(self, t: F64, position: F64, codes: I64, ids: Sequence[str]) -> None:
        """Samples t (Tc,) [s], positions (Tc, M, 3) [m] of UAVs `ids` with swarm label codes (M,)."""
        if position.shape[1] < 2:
            return
        self.add_pairs(t, upper_pair_distances(position), codes, ids)

    def add_pairs(self, t: F64, dist: F64, codes: I64, ids: Sequence[str]) -> None:
        """`add` given the samples' `upper_pair_distances` (P, Tc) [m] instead of the positions."""
        ia, ja = upper_pairs(len(codes))
        if ia.size == 0:
            return
        inter = codes[ia] != codes[ja]
        d_inter, d_intra = _rows(dist, inter), _rows(dist, ~inter)
        i_inter, j_inter, i_intra, j_intra = ia[inter], ja[inter], ia[~inter], ja[~inter]
        self.inter.offer(d_inter, t, i_inter, j_inter, ids)
        self.intra_all_t.offer(d_intra, t, i_intra, j_intra, ids)
        close = d_inter < self.d0  # NaN (absent) compares False
        if close.any():
            self.violations += int(np.count_nonzero(close))
            # the distances in (sample, pair) order, as a (Tc, P) layout would list them
            self.penalty += intrusion_penalty(d_inter.T[close.T], self.d0)
            for col in np.flatnonzero(close.any(axis=1)).tolist():
                self.violating_pairs.add((ids[int(i_inter[col])], ids[int(j_inter[col])]))
        late = settled(t, self.settle_s)
        if late.any() and d_intra.size:
            d_late = _rows(d_intra.T, late).T
            self.intra.offer(d_late, t[late], i_intra, j_intra, ids)
            close = d_late < self.d0
            if close.any():
                self.intra_violations += int(np.count_nonzero(close))
                self.intra_penalty += intrusion_penalty(d_late.T[close.T], self.d0)

    def inter_safety(self) -> Safety:
        return Safety(self.violations, self.penalty, self.inter.distance)

    def intra_safety(self) -> Safety:
        return Safety(self.intra_violations, self.intra_penalty, self.intra.distance)


def separation_of(
    t: F64, position: F64, labels: ArrayLike, ids: Sequence[str], d0: float, settle_s: float = INTRA_SETTLE_S
) -> Separation:
    """The separation of one run: times (T,) [s], positions (T, N, 3) [m], labels and ids (N,)."""
    sep = Separation(d0, settle_s)
    codes = label_codes(labels)
    n_t, n = position.shape[:2]
    for sl in time_chunks(n_t, n):
        sep.add(t[sl], position[sl], codes, ids)
    return sep


def trajectory_separation(
    traj: Trajectory, d0: float | None = None, settle_s: float = INTRA_SETTLE_S
) -> Separation:
    """The separation of a recorded run (d0 [m] defaults to the run's params.d0)."""
    return separation_of(
        traj.t, traj.position, traj.swarm, traj.ids, traj.params.d0 if d0 is None else d0, settle_s
    )


def safety(position: ArrayLike, labels: ArrayLike, d0: float) -> Safety:
    """Inter-swarm `Safety` of one run (T, N, 3) [m] with labels (N,), without times or ids."""
    pos = np.asarray(position, dtype=np.float64)
    if pos.ndim != 3:
        raise ValueError(f"safety takes one run (T, N, 3); got {pos.shape}")
    no_time = np.full(pos.shape[0], -math.inf)  # no sample is settled: the intra part stays empty
    return separation_of(no_time, pos, labels, [str(k) for k in range(pos.shape[1])], d0).inter_safety()
