"""Order parameters, transfer functions and fitness of docs/spec/model.md §4.1–4.2 (eq 16–24, corrected).

Pure NumPy. Positions in m and velocities in m/s, world frame of `zenswarm.model` (z up). Arrays are
shaped (T, N, 3) for one run or (B, T, N, 3) for a batch of runs; labels are (N,) or (B, N) of any
dtype (only equality matters).

**UAVs that leave mid-run.** A UAV is *active* at sample t when its position and velocity are finite
(the engine writes NaN rows once a swarm has arrived; a batch of runs of different N can be padded
with NaN UAVs in the same way). Every order parameter is first averaged per sample over the active
UAVs of that sample, then averaged over the samples that count:

* ξ_col(t) = Σ_{i≠j active} Θ(d_col − d_ij(t)) / (N_t (N_t − 1)); counts when N_t ≥ 2;
* ξ_cor(t) = Σ_{i≠j active, s_i = s_j} û_i·û_j / P_t, P_t the number of such ordered same-label pairs;
  counts when P_t ≥ 1 (so also N_t ≥ 2); û is the unit velocity (zero if |v| < 1e−9);
* ξ_vel(t) = Σ_{i active} |v_i(t)| / N_t; counts when N_t ≥ 1.

With a constant set of N UAVs this is exactly eq 16, 18, 19 (1/(T·N(N−1)) Σ_t Σ_i Σ_{j≠i}). A run where
no sample counts gives ξ_col = 0 (no recorded risk) and ξ_cor = ξ_vel = NaN (undefined; F is then NaN).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from zenswarm.params import Params

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]

CHUNK_ELEMENTS = 2_000_000
"""Soft cap on the number of (t, i, j) pair elements held at once [elements of a (Tc, N, N) array]."""

_EPS_SPEED = 1e-9


# ---------------------------------------------------------------------------------------------------
# transfer functions (eq 17, 20–22)


@overload
def Theta(x: float) -> float: ...
@overload
def Theta(x: F64) -> F64: ...
def Theta(x: float | F64) -> float | F64:
    """Heaviside step of eq 17: 0 for x < 0, ½ at x = 0, 1 for x > 0."""
    out = np.heaviside(np.asarray(x, dtype=np.float64), 0.5)
    return float(out) if np.ndim(x) == 0 else out


@overload
def S(x: float, x0: float, d: float) -> float: ...
@overload
def S(x: F64, x0: float, d: float) -> F64: ...
def S(x: float | F64, x0: float, d: float) -> float | F64:
    """Smooth decreasing step of eq 21: 1 for x ≤ x0 − d, ½(1 − cos(π(x − x0)/d)) between, 0 for x ≥ x0."""
    if d <= 0:
        raise ValueError(f"S needs a width d > 0, got {d}")
    xa = np.asarray(x, dtype=np.float64)
    ramp = 0.5 * (1.0 - np.cos(np.pi * (xa - x0) / d))
    out = np.where(xa <= x0 - d, 1.0, np.where(xa >= x0, 0.0, ramp))
    return float(out) if np.ndim(x) == 0 else out


@overload
def F1(x: float, x0: float, d: float) -> float: ...
@overload
def F1(x: F64, x0: float, d: float) -> F64: ...
def F1(x: float | F64, x0: float, d: float) -> float | F64:
    """Increasing sigmoid of eq 20: 1 − S(x, x0, d) (0 below x0 − d, 1 at or above x0)."""
    if np.ndim(x) == 0:
        return 1.0 - S(float(x), x0, d)
    return 1.0 - S(np.asarray(x, dtype=np.float64), x0, d)


@overload
def F2(x: float, a: float) -> float: ...
@overload
def F2(x: F64, a: float) -> F64: ...
def F2(x: float | F64, a: float) -> float | F64:
    """Sharp peak of eq 22 (corrected, defect F6): a²/(x + a)²; 1 at x = 0, ¼ at x = a."""
    xa = np.asarray(x, dtype=np.float64)
    out = a * a / ((xa + a) * (xa + a))
    return float(out) if np.ndim(x) == 0 else out


# ---------------------------------------------------------------------------------------------------
# order parameters (eq 16, 18, 19)


@dataclass(frozen=True, slots=True)
class OrderParameters:
    """ξ_col (fraction of ordered pairs inside d_col), ξ_cor (mean cosine, same label), ξ_vel [m/s]."""

    xi_col: float
    xi_cor: float
    xi_vel: float


@dataclass(frozen=True, slots=True)
class PerSample:
    """Per-sample order parameters, (…, T) each, NaN where the sample does not count (see module doc)."""

    xi_col: F64
    xi_cor: F64
    xi_vel: F64


def label_codes(labels: ArrayLike) -> I64:
    """Integer codes for swarm labels of any dtype, same shape as `labels`."""
    arr = np.asarray(labels)
    _, inverse = np.unique(arr.ravel(), return_inverse=True)
    return inverse.reshape(arr.shape).astype(np.int64)


def active_mask(position: F64, velocity: F64) -> Bool:
    """True where a UAV is present: finite position and velocity; shape (…, T, N)."""
    # per component rather than `.all(axis=-1)`: a reduction over an axis of 3 is several times slower
    out = np.isfinite(position[..., 0])
    for a, k in ((position, 1), (position, 2), (velocity, 0), (velocity, 1), (velocity, 2)):
        out &= np.isfinite(a[..., k])
    return out


def pair_distance_matrix(position: F64) -> F64:
    """d_ij = |p_j − p_i| [m] for every sample: (Tc, N, 3) → (Tc, N, N); NaN rows propagate.

    Elementwise arithmetic only (no BLAS), so a pair's value does not depend on what else is in the
    batch: the running and batch metrics see bit-identical distances."""
    sq = np.zeros(position.shape[:2] + position.shape[1:2])
    for k in range(3):
        x = position[:, :, k]
        dk = x[:, None, :] - x[:, :, None]
        sq += dk * dk
    return np.sqrt(sq)


def pair_dot_matrix(a: F64) -> F64:
    """a_i·a_j for every sample: (Tc, N, 3) → (Tc, N, N), elementwise (batch-independent rounding)."""
    out = np.zeros(a.shape[:2] + a.shape[1:2])
    for k in range(3):
        x = a[:, :, k]
        out += x[:, :, None] * x[:, None, :]
    return out


@functools.lru_cache(maxsize=64)
def upper_pairs(m: int) -> tuple[I64, I64]:
    """`np.triu_indices(m, 1)` (every unordered pair, row-major), cached and read-only."""
    ia, ja = np.triu_indices(m, 1)
    ia.flags.writeable = ja.flags.writeable = False
    return ia, ja


@functools.lru_cache(maxsize=64)
def _pair_starts(m: int) -> tuple[int, ...]:
    """Row of pair (i, i+1) in `upper_pairs(m)` for i = 0..m−1, and the number of pairs last."""
    return (0, *np.cumsum([m - 1 - i for i in range(m)]).tolist())


def pair_op(x: NDArray[Any], op: np.ufunc, out: NDArray[Any]) -> NDArray[Any]:
    """out[p] = op(x[j], x[i]) for the pairs p = (i, j) of `upper_pairs(N)`; x (N, S), out (P, S)."""
    rows = _pair_starts(len(x))
    for i in range(len(x) - 1):
        op(x[i + 1 :], x[i], out=out[rows[i] : rows[i + 1]])
    return out


def upper_pair_distances(position: F64) -> F64:
    """d_ij [m] of the unordered pairs of `upper_pairs(N)` at every sample, pair-major:
    (Tc, N, 3) → (P, Tc); NaN where either position is. Bit-equal to `pair_distance_matrix`
    [:, i, j] (the same ((0 + dx²) + dy²) + dz², dx = x_j − x_i) at a fraction of its work."""
    n_t, n = position.shape[:2]
    xyz = np.ascontiguousarray(position.transpose(2, 1, 0))  # (3, N, Tc)
    n_p = n * (n - 1) // 2
    out = np.empty((n_p, n_t))
    tmp = np.empty((n_p, n_t))
    for k in range(3):
        pair_op(xyz[k], np.subtract, tmp)
        if k == 0:
            np.multiply(tmp, tmp, out=out)  # = 0 + dx²: a square is never −0
        else:
            np.multiply(tmp, tmp, out=tmp)
            out += tmp
    return np.sqrt(out, out=out)


def time_chunks(n_samples: int, n_uavs: int) -> list[slice]:
    """Slices over T so that each chunk holds at most ~CHUNK_ELEMENTS (t, i, j) elements."""
    per = max(1, CHUNK_ELEMENTS // max(1, n_uavs * n_uavs))
    return [slice(a, min(a + per, n_samples)) for a in range(0, n_samples, per)]


PAIR_PATH_MIN_SAMPLES = 32
"""`per_sample_coded` takes the pair path (`per_sample_pairs`) from this many samples on; below, the
dense (Tc, N, N) one costs fewer calls (the recorder's few ticks at a time). Both give the same bits."""

_Plan = tuple[tuple[tuple[int, int, int], ...], int | None, int]


@functools.lru_cache(maxsize=64)
def _cosine_sum_plan(codes: tuple[int, ...]) -> _Plan:
    """numpy's pairwise summation of the row-major (N, N) matrix of `where(same_pair, cosine, 0)`
    (what `.sum(axis=(1, 2))` does per sample), with the structural zeros (diagonal, other swarms)
    left out: adding +0 changes no partial sum, and no cosine is −0 (it is 0 + …, see
    `pair_dot_matrix`). Returns the additions as (out, a, b) slots, the root slot (None: no
    same-swarm pair) and the slot count; slots 0..S−1 are the same-swarm pairs of `upper_pairs`
    order, further slots temporaries. numpy's scheme (`pairwise_sum`): fewer than 8 entries added in
    turn, at most 128 with eight strided accumulators, otherwise halved at a multiple of 8."""
    n = len(codes)
    ia, ja = upper_pairs(n)
    same = [p for p in range(len(ia)) if codes[ia[p]] == codes[ja[p]]]
    slot = np.full((n, n), -1, dtype=np.int64)
    for s_, p in enumerate(same):
        slot[ia[p], ja[p]] = slot[ja[p], ia[p]] = s_
    entry = slot.ravel().tolist()
    ops: list[tuple[int, int, int]] = []
    count = [len(same)]

    def add(a: int | None, b: int | None) -> int | None:
        if a is None:
            return b
        if b is None:
            return a
        ops.append((count[0], a, b))
        count[0] += 1
        return count[0] - 1

    def get(f: int) -> int | None:
        return None if entry[f] < 0 else int(entry[f])

    root = pairwise_sum(get, add, 0, n * n)
    return tuple(ops), root, count[0]


T = TypeVar("T")
PW_BLOCKSIZE = 128
"""numpy's pairwise-summation block size."""


def pairwise_sum(
    get: Callable[[int], T | None], add: Callable[[T | None, T | None], T | None], lo: int, n: int
) -> T | None:
    """Entries lo..lo+n−1 added in the order of numpy's pairwise summation (what `np.sum` does along
    a contiguous axis): fewer than 8 in turn, at most `PW_BLOCKSIZE` with eight strided
    accumulators, otherwise halved at a multiple of 8. `get(f)` is entry f (None: a structural
    zero); `add` combines two partial sums (None: nothing yet). Reproducing this order is what
    keeps sums over subsets bit-equal to numpy's sum over the whole matrix."""
    if n < 8:
        res = None
        for f in range(lo, lo + n):
            res = add(res, get(f))
        return res
    if n <= PW_BLOCKSIZE:
        r = [get(lo + k) for k in range(8)]
        i = 8
        while i < n - n % 8:
            for k in range(8):
                r[k] = add(r[k], get(lo + i + k))
            i += 8
        res = add(add(add(r[0], r[1]), add(r[2], r[3])), add(add(r[4], r[5]), add(r[6], r[7])))
        for f in range(lo + i, lo + n):
            res = add(res, get(f))
        return res
    half = n // 2
    half -= half % 8
    return add(pairwise_sum(get, add, lo, half), pairwise_sum(get, add, lo + half, n - half))


@functools.lru_cache(maxsize=64)
def _swarm_members(codes: tuple[int, ...]) -> tuple[I64, ...]:
    """The UAV indices of each label code present, by code."""
    c = np.asarray(codes, dtype=np.int64)
    return tuple(np.flatnonzero(c == k) for k in sorted(set(codes)))  # (np.unique: +28 ms importing numpy.ma)


@functools.lru_cache(maxsize=64)
def _same_pair_rows(codes: tuple[int, ...]) -> I64:
    """Rows of `upper_pairs(N)` whose two UAVs have the same label code, ascending (read-only)."""
    ia, ja = upper_pairs(len(codes))
    c = np.asarray(codes, dtype=np.int64)
    rows = np.flatnonzero(c[ia] == c[ja])
    rows.flags.writeable = False
    return rows


def per_sample_pairs(
    dist: F64, position: F64, velocity: F64, codes: I64, d_col: float
) -> tuple[F64, F64, F64]:
    """`per_sample_coded` of samples (Tc, N, 3) given their `upper_pair_distances` (P, Tc).

    The same values bit for bit, with the pair work on the N(N−1)/2 unordered pairs only: ξ_col's
    Σ Θ(d_col − d_ij) over ordered pairs is a sum of halves (exact in any order), so 2·#{d < d_col}
    + #{d = d_col} over the active unordered pairs; ξ_cor's cosines are those of the same-swarm
    pairs (the products commute), summed in numpy's order (`_cosine_sum_plan`); ξ_vel and the
    counts are the dense path's own calls on the same (Tc, N) layout."""
    n_t, n = position.shape[:2]
    key = tuple(int(c) for c in codes)
    act = active_mask(position, velocity)  # (Tc, N)
    v = np.where(act[..., None], velocity, 0.0)
    n_act = act.sum(axis=1)
    n_pairs = n_act * (n_act - 1)
    lt = dist < d_col  # NaN (absent position) compares False
    eq = dist == d_col
    act_t = np.ascontiguousarray(act.T)  # (N, Tc)
    pos_fin = np.isfinite(position[..., 0]) & np.isfinite(position[..., 1]) & np.isfinite(position[..., 2])
    if not np.array_equal(pos_fin, act):  # a position without a velocity: mask such pairs explicitly
        both = pair_op(act_t, np.logical_and, np.empty(dist.shape, dtype=np.bool_))
        lt &= both
        eq &= both
    risk = 2 * np.count_nonzero(lt, axis=0)
    if eq.any():
        risk = risk + np.count_nonzero(eq, axis=0)
    col = np.where(n_pairs > 0, risk.astype(np.float64) / np.maximum(n_pairs, 1), np.nan)
    speed = np.sqrt(np.einsum("tik,tik->ti", v, v))  # the dense path's call on its layout
    vel = np.where(n_act > 0, np.where(act, speed, 0.0).sum(axis=1) / np.maximum(n_act, 1), np.nan)
    ops, root, n_slots = _cosine_sum_plan(key)
    if root is None:
        cos_sum = np.zeros(n_t)
    else:
        # unit velocities (N, Tc) per component; 0 where |v| ≤ 1e−9, so also for absent UAVs
        sp_t = np.ascontiguousarray(speed.T)
        moving, floor = sp_t > _EPS_SPEED, np.maximum(sp_t, _EPS_SPEED)
        vt = np.ascontiguousarray(v.transpose(2, 1, 0))  # (3, N, Tc)
        rows = _same_pair_rows(key)
        ia, ja = upper_pairs(n)
        si, sj = ia[rows], ja[rows]
        cos = np.zeros((len(rows), n_t))
        for k in range(3):
            u = np.where(moving, vt[k] / floor, 0.0)
            cos += u[si] * u[sj]  # ((0 + ux_i ux_j) + uy_i uy_j) + uz_i uz_j, as pair_dot_matrix
        slots: list[F64 | None] = [*cos, *([None] * (n_slots - len(rows)))]
        for o, a, b in ops:
            slots[o] = slots[a] + slots[b]  # type: ignore[operator]
        total = slots[root]
        assert total is not None
        cos_sum = total
    n_same = np.zeros(n_t, dtype=np.int64)  # ordered same-swarm pairs of active UAVs
    for c in _swarm_members(key):
        m_s = act_t[c].sum(axis=0)  # active UAVs of the swarm
        n_same += m_s * (m_s - 1)
    cor = np.where(n_same > 0, cos_sum / np.maximum(n_same, 1), np.nan)
    return col, cor, vel


def per_sample_coded(position: F64, velocity: F64, codes: I64, d_col: float) -> tuple[F64, F64, F64]:
    """Per-sample ξ_col, ξ_cor, ξ_vel of one run: (T, N, 3), (T, N, 3), (N,) → three (T,) arrays."""
    n_t, n = position.shape[:2]
    if n_t >= PAIR_PATH_MIN_SAMPLES and n >= 2:
        out = [np.full(n_t, np.nan) for _ in range(3)]
        for sl in time_chunks(n_t, n):
            pos, v = position[sl], velocity[sl]
            parts = per_sample_pairs(upper_pair_distances(pos), pos, v, codes, d_col)
            for o, x in zip(out, parts, strict=True):
                o[sl] = x
        return out[0], out[1], out[2]
    col = np.full(n_t, np.nan)
    cor = np.full(n_t, np.nan)
    vel = np.full(n_t, np.nan)
    off_diag = ~np.eye(n, dtype=np.bool_)
    same = (codes[:, None] == codes[None, :]) & off_diag
    for sl in time_chunks(n_t, n):
        pos, v = position[sl], velocity[sl]
        act = active_mask(pos, v)  # (Tc, N)
        pos = np.where(act[..., None], pos, 0.0)
        v = np.where(act[..., None], v, 0.0)
        pair = act[:, :, None] & act[:, None, :] & off_diag  # (Tc, N, N)
        n_act = act.sum(axis=1)
        n_pairs = n_act * (n_act - 1)
        dist = pair_distance_matrix(pos)
        risk = np.where(pair, np.heaviside(d_col - dist, 0.5), 0.0).sum(axis=(1, 2))
        col[sl] = np.where(n_pairs > 0, risk / np.maximum(n_pairs, 1), np.nan)
        speed = np.sqrt(np.einsum("tik,tik->ti", v, v))
        unit = np.where((speed > _EPS_SPEED)[..., None], v / np.maximum(speed, _EPS_SPEED)[..., None], 0.0)
        cosine = pair_dot_matrix(unit)
        same_pair = pair & same
        n_same = same_pair.sum(axis=(1, 2))
        cor[sl] = np.where(
            n_same > 0, np.where(same_pair, cosine, 0.0).sum(axis=(1, 2)) / np.maximum(n_same, 1), np.nan
        )
        vel[sl] = np.where(n_act > 0, np.where(act, speed, 0.0).sum(axis=1) / np.maximum(n_act, 1), np.nan)
    return col, cor, vel


def _as_batch(position: ArrayLike, velocity: ArrayLike, labels: ArrayLike) -> tuple[F64, F64, I64, bool]:
    pos = np.asarray(position, dtype=np.float64)
    vel = np.asarray(velocity, dtype=np.float64)
    if pos.shape != vel.shape or pos.ndim not in (3, 4) or pos.shape[-1] != 3:
        raise ValueError(
            f"position/velocity must both be (T, N, 3) or (B, T, N, 3); got {pos.shape}, {vel.shape}"
        )
    single = pos.ndim == 3
    if single:
        pos, vel = pos[None], vel[None]
    codes = label_codes(labels)
    n = pos.shape[2]
    if codes.ndim == 1:
        codes = np.broadcast_to(codes, (pos.shape[0], n))
    if codes.shape != (pos.shape[0], n):
        raise ValueError(f"labels must be (N,) or (B, N) with N = {n}; got {codes.shape}")
    return pos, vel, codes, single


def per_sample_order_parameters(
    position: ArrayLike, velocity: ArrayLike, labels: ArrayLike, *, d_col: float
) -> PerSample:
    """ξ_col, ξ_cor, ξ_vel per sample, shape (T,) or (B, T); NaN where a sample does not count."""
    pos, vel, codes, single = _as_batch(position, velocity, labels)
    parts = [per_sample_coded(pos[b], vel[b], codes[b], d_col) for b in range(pos.shape[0])]
    col, cor, spd = (np.stack([p[k] for p in parts]) for k in range(3))
    if single:
        col, cor, spd = col[0], cor[0], spd[0]
    return PerSample(col, cor, spd)


class ExactSum:
    """Correctly rounded running sum (Shewchuk partials, as `math.fsum`): equals `math.fsum` of the
    same values in any order, so an incremental mean matches the batch one bit for bit."""

    __slots__ = ("_partials",)

    def __init__(self) -> None:
        self._partials: list[float] = []

    def add(self, x: float) -> None:
        i = 0
        for y in self._partials:
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo:
                self._partials[i] = lo
                i += 1
            x = hi
        self._partials[i:] = [x]

    @property
    def value(self) -> float:
        return math.fsum(self._partials)


def _mean_counted(x: F64, empty: float) -> F64:
    """Mean over the last axis of the finite entries (a correctly rounded sum); `empty` if none."""
    rows = np.atleast_2d(x)
    out = np.full(rows.shape[0], empty)
    for b, row in enumerate(rows):
        ok = row[np.isfinite(row)]
        if ok.size:
            out[b] = math.fsum(ok.tolist()) / ok.size
    return out


def order_of_samples(col: F64, cor: F64, vel: F64) -> OrderParameters:
    """The run's order parameters from its per-sample ones (T,) each (`per_sample_coded`)."""
    return OrderParameters(
        float(_mean_counted(col, 0.0)[0]),
        float(_mean_counted(cor, math.nan)[0]),
        float(_mean_counted(vel, math.nan)[0]),
    )


def batch_order_parameters(
    position: ArrayLike, velocity: ArrayLike, labels: ArrayLike, *, d_col: float
) -> tuple[F64, F64, F64]:
    """(ξ_col, ξ_cor, ξ_vel), each (B,), for a batch (B, T, N, 3); labels (N,) or (B, N)."""
    ps = per_sample_order_parameters(position, velocity, labels, d_col=d_col)
    col, cor, spd = (np.atleast_2d(a) for a in (ps.xi_col, ps.xi_cor, ps.xi_vel))
    return _mean_counted(col, 0.0), _mean_counted(cor, math.nan), _mean_counted(spd, math.nan)


def order_parameters(
    position: ArrayLike, velocity: ArrayLike, labels: ArrayLike, *, d_col: float
) -> OrderParameters:
    """ξ_col, ξ_cor, ξ_vel of one run (T, N, 3) with labels (N,) (eq 16, 18, 19; see module doc)."""
    if np.ndim(position) != 3:
        raise ValueError("order_parameters takes one run (T, N, 3); use batch_order_parameters for batches")
    col, cor, spd = batch_order_parameters(position, velocity, labels, d_col=d_col)
    return OrderParameters(float(col[0]), float(cor[0]), float(spd[0]))


# ---------------------------------------------------------------------------------------------------
# fitness (eq 23–24)


@dataclass(frozen=True, slots=True)
class Fitness:
    """F = F_cor·F_col·F_speed and its factors, with the order parameters they came from."""

    F: float
    F_cor: float
    F_col: float
    F_speed: float
    order: OrderParameters


@overload
def fitness_value(
    xi_col: float, xi_cor: float, xi_vel: float, *, a_up: float, v_flock: float, v_up: float
) -> float: ...
@overload
def fitness_value(
    xi_col: F64, xi_cor: F64, xi_vel: F64, *, a_up: float, v_flock: float, v_up: float
) -> F64: ...
def fitness_value(
    xi_col: float | F64, xi_cor: float | F64, xi_vel: float | F64, *, a_up: float, v_flock: float, v_up: float
) -> float | F64:
    """F = Θ(ξ_cor)ξ_cor · F2(ξ_col, a_up) · F1(ξ_vel, v_flock, v_up) (eq 23–24); NaN in → NaN out."""
    col = np.asarray(xi_col, dtype=np.float64)
    cor = np.asarray(xi_cor, dtype=np.float64)
    spd = np.asarray(xi_vel, dtype=np.float64)
    f_cor = np.heaviside(cor, 0.5) * cor
    out = f_cor * F2(col, a_up) * F1(spd, v_flock, v_up)
    return float(out) if out.ndim == 0 else out


def fitness_from_order(order: OrderParameters, params: Params) -> Fitness:
    """The fitness of given order parameters, with d_col/a_up/v_flock/v_up from `params`."""
    f_cor = Theta(order.xi_cor) * order.xi_cor if math.isfinite(order.xi_cor) else math.nan
    f_col = F2(order.xi_col, params.a_up)
    f_speed = F1(order.xi_vel, params.v_flock, params.v_up) if math.isfinite(order.xi_vel) else math.nan
    return Fitness(f_cor * f_col * f_speed, f_cor, f_col, f_speed, order)


def fitness(position: ArrayLike, velocity: ArrayLike, labels: ArrayLike, params: Params) -> Fitness:
    """Fitness of one run (T, N, 3) with labels (N,); ξ_col uses params.d_col."""
    return fitness_from_order(order_parameters(position, velocity, labels, d_col=params.d_col), params)


def batch_fitness(position: ArrayLike, velocity: ArrayLike, labels: ArrayLike, params: Params) -> F64:
    """F for each run of a batch (B, T, N, 3); labels (N,) or (B, N). Returns (B,)."""
    col, cor, spd = batch_order_parameters(position, velocity, labels, d_col=params.d_col)
    return fitness_value(col, cor, spd, a_up=params.a_up, v_flock=params.v_flock, v_up=params.v_up)
