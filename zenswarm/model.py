"""The flight model of model.md §1-3, as pure functions: numpy in, numpy out.

Frame: right-handed, metres, z up; velocities in m/s; time in s. Nothing here does I/O, reads a clock
or knows about processes. Both runtimes call `decide`:

* the in-process engine with every active UAV as focal and all candidate pairs at once;
* a UAV process with itself as the only focal UAV and its peers' broadcast states.

**Bit-equality across runtimes.** A `Fleet` lists UAVs in canonical order (`canonical_order`). Pair
terms are computed elementwise (IEEE-exact arithmetic only: + − × ÷ √, no SIMD-variant
transcendental functions on the default path) and summed per focal UAV with `np.bincount`, which
accumulates sequentially in pair order. Pairs are ordered by focal, then neighbour, in canonical
order, so a UAV's sums see the same addends in the same order whatever else is in the batch.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from typing import Final, cast

import numpy as np
from numpy.typing import NDArray

from zenswarm import avoidance
from zenswarm.params import Params

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]

_EPS: Final = 1e-9
_E_Z: Final = np.array([0.0, 0.0, 1.0])


def canonical_order(ids: list[str]) -> list[int]:
    """Indices that sort UAV ids naturally ('uav2' < 'uav10'): the neighbour order of both runtimes."""
    return sorted(range(len(ids)), key=lambda n: natural_key(ids[n]))


def natural_key(uav_id: str) -> tuple[tuple[int, int | str], ...]:
    """The sort key of `canonical_order`: digit runs compare as numbers."""
    return tuple((0, int(tok)) if tok.isdigit() else (1, tok) for tok in re.findall(r"\d+|\D+", uav_id))


@dataclass(frozen=True, slots=True)
class Fleet:
    """States of the UAVs one decision sees, in canonical order (N rows).

    `swarm` holds integer codes whose order is the order of the swarm labels (the overtaking
    tie-break compares labels); `fixed_wing` is True for fixed-wing, False for quadrotor UAVs.
    """

    pos: F64  # (N, 3) m
    vel: F64  # (N, 3) m/s
    swarm: I64  # (N,)
    goal: F64  # (N, 3) m, the swarm's end point
    fixed_wing: Bool  # (N,)


@dataclass(frozen=True, slots=True)
class Decision:
    """New velocities of the focal UAVs and the updated CPA latches of the pairs."""

    vel: F64  # (M, 3) m/s, rows in the order of `focal`
    latched: Bool  # (P,), per candidate pair
    threats: I64  # (M,), number of CPA threats |O_i| per focal UAV (diagnostic)


@dataclass(frozen=True, slots=True)
class Gains:
    """Per-UAV weights and gains, for batches whose rows fly different parameter sets (optimiser).

    Each array has one entry per fleet row; where given, it replaces the scalar of `Params`
    (`w`: rows w1..w4, shape (4, N); `k`, `k_cpa`: (N,)). Multiplying by an array entry is the
    same IEEE operation as by the scalar, so a row's result equals a run with those `Params`.
    """

    w: F64  # (4, N)
    k: F64  # (N,)
    k_cpa: F64  # (N,)


@dataclass(frozen=True, slots=True)
class Forces:
    """The force terms of the focal UAVs (model.md §2-3), each (M, 3), before combination."""

    sep: F64  # repulsion f_sep (intra-swarm and safety net) [m/s]
    cpa: F64  # inter-swarm CPA force f_cpa [m/s]
    ali: F64  # alignment f_ali [m/s]
    cen: F64  # cohesion f_cen [m]
    tar: F64  # target f_tar (unit, or raw [m])
    latched: Bool  # (P,), the CPA latches after this step
    threats: I64  # (M,), |O_i|


def dense_pairs(n: int, focal: I64) -> tuple[I64, I64]:
    """All ordered candidate pairs (i, j), i in `focal`, j ≠ i, sorted by (i, j)."""
    j = np.arange(n, dtype=np.int64)
    ii = np.repeat(focal, n)
    jj = np.tile(j, len(focal))
    keep = ii != jj
    return ii[keep], jj[keep]


# Internally vectors are stored component-major, (3, K): row c is component c of K vectors. Rows are
# then contiguous and per-vector scalars (K,) broadcast without reshaping.


def _norm(x: F64) -> F64:
    """|x| of the columns of a (3, K) array, summed x² + y² + z² left to right."""
    sq = x * x
    return cast(F64, np.sqrt(sq[0] + sq[1] + sq[2]))


def _dot(a: F64, b: F64) -> F64:
    """Column-wise a·b of (3, K) arrays, summed left to right."""
    ab = a * b
    return cast(F64, ab[0] + ab[1] + ab[2])


_NEXT: Final = np.array([1, 2, 0])
_PREV: Final = np.array([2, 0, 1])


def _cross(a: F64, b: F64) -> F64:
    """Columns a × b; row c is a[c+1]·b[c+2] − a[c+2]·b[c+1] (indices mod 3)."""
    return a.take(_NEXT, axis=0) * b.take(_PREV, axis=0) - a.take(_PREV, axis=0) * b.take(_NEXT, axis=0)


def _unit(x: F64, n: F64 | None = None) -> F64:
    """Columns x/|x|, the zero vector where |x| < 1e-9 (model.md §0); `n` is |x| if known."""
    if n is None:
        n = _norm(x)
    small = n < _EPS
    if not np.count_nonzero(small):  # (`ndarray.any` goes through a Python wrapper: slower)
        return x / n
    return np.where(small, 0.0, x / np.where(small, 1.0, n))


_DOWN_Y: Final = np.array([[0.0], [-1.0], [0.0]])


def _starboard(v: F64, v_n: F64 | None = None) -> F64:
    """`starboard` on a (3, K) array; `v_n` is |v| if known."""
    side = np.zeros_like(v)  # (v_y, −v_x, 0)
    side[0] = v[1]
    np.negative(v[0], out=side[1])
    side_n = _norm(side)
    vertical = side_n < 1e-6 * (_norm(v) if v_n is None else v_n)
    if not np.count_nonzero(vertical):
        return _unit(side, side_n)
    # model.md §0 fixes (0, −1, 0) for vertical flight; we flip it for descents, so that
    # starboard(−v) = −starboard(v) holds there too and a vertical head-on pair still separates
    return np.where(vertical, _DOWN_Y * np.where(v[2] < 0.0, -1.0, 1.0), _unit(side, side_n))


def starboard(v: F64) -> F64:
    """Horizontal right-hand side unit(v × e_z) of (M, 3) velocities; if (near-)vertical,
    (0, −1, 0) climbing and (0, 1, 0) descending (model.md fixes (0, −1, 0): see `_starboard`)."""
    return np.ascontiguousarray(_starboard(np.asarray(v, dtype=np.float64).T).T)


def psi(r: F64, reach: float, r_min: float) -> F64:
    """Repulsion law ψ(r; R) = 1/√max(r, r_min) − 1/√R for r ≤ R, else 0 (eq 6)."""
    return np.where(r <= reach, 1.0 / np.sqrt(np.maximum(r, r_min)) - 1.0 / math.sqrt(reach), 0.0)


def braking_curve(r: F64, a: float, p: float) -> F64:
    """V18's braking curve D(r, a, p) (eq 8, '0 < rp' fixed): the speed that can be stopped in r."""
    rp = r * p
    out = np.where(rp < a / p, rp, np.sqrt(np.maximum(2.0 * a * r - a * a / (p * p), 0.0)))
    return np.where(r <= 0.0, 0.0, out)


def _sum_per_focal(idx: I64, values: F64, n: int) -> F64:
    """Per-focal sums (q, n) of the columns of `values` (q, K), column k going to focal idx[k].

    One `np.bincount` over keys c·n + idx: each bin still adds its terms one by one in pair order.
    """
    q = len(values)
    keys = (idx + _row_offsets(q, n)).ravel()
    sums = np.bincount(keys, weights=values.ravel(), minlength=q * n)
    return cast(F64, sums).reshape(q, n)


@functools.lru_cache(maxsize=256)
def _row_offsets(q: int, n: int) -> I64:
    """The bin offsets c·n (q, 1) of `_sum_per_focal`, cached (read-only)."""
    out = n * np.arange(q, dtype=np.int64)[:, None]
    out.flags.writeable = False
    return out


def _mean_per_focal(idx: I64, values: F64, n: int) -> tuple[F64, I64]:
    """Per-focal means (q, n) of the columns of `values` (0 where none) and the counts (n,)."""
    count = np.bincount(idx, minlength=n)
    return _sum_per_focal(idx, values, n) / np.maximum(count, 1), count


def decide(
    fleet: Fleet,
    focal: I64,
    pair_i: I64,
    pair_j: I64,
    latched: Bool,
    p: Params,
    gains: Gains | None = None,
) -> Decision:
    """One synchronous decision step (model.md §3.7) for the `focal` UAVs of `fleet`.

    `pair_i`/`pair_j` index `fleet`; they must cover every pair within range of each focal UAV
    (a superset is fine: out-of-range pairs are filtered here) and be sorted by (i, j).
    `latched[k]` is the CPA latch of pair k from the previous step. Reads the state at n−1 only.
    `gains` optionally gives per-UAV weights and gains (a batch of different parameter sets).
    """
    own_vel, terms = _forces(fleet, focal, pair_i, pair_j, latched, p, gains)
    v_des = _combine(own_vel, terms, p, None if gains is None else gains.w.take(focal, axis=1))
    new_vel = _constrain(own_vel, v_des, fleet.fixed_wing[focal], p)
    return Decision(
        vel=np.ascontiguousarray(new_vel.T), latched=terms[5], threats=terms[6].astype(np.int64, copy=False)
    )


def forces(
    fleet: Fleet,
    focal: I64,
    pair_i: I64,
    pair_j: I64,
    latched: Bool,
    p: Params,
    gains: Gains | None = None,
) -> Forces:
    """The force terms of `decide` (same arguments), uncombined and unconstrained."""
    _, (sep, cpa, ali, cen, tar, new_latched, threats) = _forces(
        fleet, focal, pair_i, pair_j, latched, p, gains
    )

    def rows(x: F64) -> F64:
        return np.ascontiguousarray(x.T)

    return Forces(
        sep=rows(sep),
        cpa=rows(cpa),
        ali=rows(ali),
        cen=rows(cen),
        tar=rows(tar),
        latched=new_latched,
        threats=threats.astype(np.int64, copy=False),
    )


def combine(own_vel: F64, f: Forces, p: Params, weights: F64 | None = None) -> F64:
    """Desired velocities v_des (M, 3) of eq 15 / Algorithm 1; `weights` (4, M) replace w1..w4."""
    terms = (f.sep.T, f.cpa.T, f.ali.T, f.cen.T, f.tar.T, f.latched, f.threats)
    return np.ascontiguousarray(_combine(np.asarray(own_vel, dtype=np.float64).T, terms, p, weights).T)


_Terms = tuple[F64, F64, F64, F64, F64, Bool, I64]


def _combine(own_vel: F64, terms: _Terms, p: Params, weights: F64 | None) -> F64:
    """eq 15 / Algorithm 1 on (3, M) arrays: additive, or exclusive while a CPA threat exists."""
    f_sep, f_cpa, f_ali, f_cen, f_tar, _, threats = terms
    w1, w2, w3, w4 = (p.w1, p.w2, p.w3, p.w4) if weights is None else tuple(weights)
    repulsion = f_sep + f_cpa
    v_des: F64 = w1 * repulsion + w2 * f_ali + w3 * f_cen + w4 * f_tar
    if p.combine == "exclusive":
        # 'vo': while in conflict, only repulsion and the chosen direction (no flocking)
        conflict = own_vel + w1 * repulsion if p.avoidance == "paper" else w1 * repulsion + w4 * f_tar
        v_des = np.where(threats > 0, conflict, v_des)
    return v_des


def _forces(
    fleet: Fleet, focal: I64, pair_i: I64, pair_j: I64, latched: Bool, p: Params, gains: Gains | None
) -> tuple[F64, _Terms]:
    """Own velocities (3, M) and the force terms (each (3, M)) with the new latches and threat counts.

    Each pair term is evaluated only on the pairs of the set it is summed over (a subset keeps the
    pair order, so the sums are the same); the CPA block is skipped when no other-swarm UAV is in range.
    """
    n = len(fleet.pos)
    state = np.concatenate((fleet.vel.T, fleet.pos.T))  # (6, N): velocity, position
    diff = state.take(pair_j, axis=1) - state.take(pair_i, axis=1)  # (6, P): v_ij = v_j − v_i, p_ij
    rel = diff[3:]
    sq = diff * diff
    vv = sq[0] + sq[1] + sq[2]  # |v_ij|²
    r = np.sqrt(sq[3] + sq[4] + sq[5])  # |p_ij|
    swarm = fleet.swarm
    same = swarm[pair_j] == swarm[pair_i]
    in_s = same & (r < p.D_safe1)  # S_i
    repulse = in_s & (r < p.d_sep)  # R_i; the safety net E_i is added below
    other = (~same & (r < p.D_safe2)).nonzero()[0]
    in_o = np.zeros(len(r), dtype=np.bool_)  # O_i, the CPA threats

    # target (eq 12): the unit direction is also the preferred direction of the 'vo' rule
    own = state.take(focal, axis=1)
    own_vel = own[:3]
    to_goal = fleet.goal.take(focal, axis=0).T - own[3:]
    goal_dir = _unit(to_goal)
    f_tar = goal_dir if p.target_mode == "unit" else to_goal

    # inter-swarm CPA rule (§3.1-3.5) on the other-swarm pairs in range
    f_cpa = np.zeros((3, n))
    n_threats = np.zeros(n, dtype=np.int64)
    if p.avoidance == "vo":
        # turn-aware joint velocity selection: it only replaces the target direction
        direction, in_o, threats_m = avoidance.select(
            state[:3], fleet.fixed_wing, goal_dir, focal, pair_i, pair_j, other, diff, latched, p
        )
        n_threats[focal] = threats_m
        f_tar = direction if p.target_mode == "unit" else direction * _norm(to_goal)
        if p.inter_sep_net and len(other):  # the net acts on every other-swarm pair inside d0
            repulse[other[r[other] < p.d0]] = True
    elif len(other):
        d_o = diff.take(other, axis=1)
        v_rel, rel_o = d_o[:3], d_o[3:]
        vv_o = vv[other]
        moving = vv_o >= 1e-12
        tau = np.where(moving, -_dot(rel_o, v_rel) / np.where(moving, vv_o, 1.0), np.inf)
        miss = rel_o + v_rel * np.where(moving, tau, 0.0)
        thr = p.d0 + np.where(latched[other], p.m_off, p.m_on)
        threat = moving & (tau > 0.0) & (tau <= p.tau_h) & (_norm(miss) < thr)
        t = threat.nonzero()[0]
        in_o[other[t]] = True
        if p.inter_sep_net:
            repulse[other[~threat & (r[other] < p.d0)]] = True
        if len(t):
            ti, tj = pair_i[other[t]], pair_j[other[t]]
            vel = state[:3]
            vi, vj = vel.take(ti, axis=1), vel.take(tj, axis=1)
            rel_t, r_t = rel_o.take(t, axis=1), r[other[t]]
            e_dir = _cpa_direction(rel_t, vi, vj, miss.take(t, axis=1), swarm[ti], swarm[tj], p)
            k_cpa = p.k_cpa_effective if gains is None else gains.k_cpa.take(ti)
            magnitude = k_cpa * psi(r_t, p.D_safe2, p.r_min)
            if p.cpa_magnitude == "eq32_literal":
                h = _cross(vi, vj)
                hn = _norm(h)
                sin_a = hn / np.maximum(_norm(vi) * _norm(vj), _EPS)
                d_line = np.abs(_dot(h, rel_t)) / np.maximum(hn, _EPS)
                magnitude = magnitude * sin_a * d_line / np.maximum(r_t, p.r_min)
            f_cpa, n_threats = _mean_per_focal(ti, magnitude * e_dir, n)

    # repulsion (eq 5-6), mean over the interacting neighbours R_i
    rep = repulse.nonzero()[0]
    if len(rep):
        r_r = r[rep]
        away = -rel.take(rep, axis=1) / np.maximum(r_r, p.r_min)
        rep_i = pair_i[rep]
        k_sep = p.k if gains is None else gains.k.take(rep_i)
        f_sep, _ = _mean_per_focal(rep_i, (k_sep * psi(r_r, p.d_sep, p.r_min)) * away, n)
    else:  # what the mean over no neighbours gives (0 / 1), without a dozen calls on empty arrays
        f_sep = np.zeros((3, n))

    # alignment (eq 7-10) and cohesion (eq 11) over S_i: one mean of the rows (a_ij, p_ij)
    s = in_s.nonzero()[0]
    terms = diff.take(s, axis=1)  # (v_ij, p_ij); the v_ij rows become a_ij
    if p.alignment_mode == "friction":
        a_ij = terms[:3]  # v_ij, scaled in place by the friction gain below
        speed_rel = np.sqrt(vv[s])
        v_allowed = np.maximum(p.v_tor, braking_curve(r[s] - p.r0_tor, p.a_tor, p.k_tor))
        excess = speed_rel - v_allowed
        gain = np.where(excess > 0.0, p.C_tor * excess / np.where(speed_rel > 0, speed_rel, 1.0), 0.0)
        a_ij *= gain
    flock, _ = _mean_per_focal(pair_i[s], terms, n)

    # combination (eq 15, Algorithm 1)
    flock = flock.take(focal, axis=1)
    f_ali, f_cen = flock[:3], flock[3:]
    terms = (
        f_sep.take(focal, axis=1),
        f_cpa.take(focal, axis=1),
        f_ali,
        f_cen,
        f_tar,
        in_o,
        n_threats[focal],
    )
    return own_vel, terms


def _cpa_direction(rel: F64, vi: F64, vj: F64, miss: F64, si: I64, sj: I64, p: Params) -> F64:
    """Avoidance direction ê_ij of eq 32 with the corrected sign and the §3.3 fallbacks, (3, K).

    The head-on and overtaking fallbacks are evaluated only if some pair needs them.
    """
    h = _cross(vi, vj)
    hn = _norm(h)
    side = np.where(_dot(h, rel) >= 0.0, -1.0, 1.0)
    crossing_dir = side * (h / np.where(hn > 0, hn, 1.0))
    if p.cpa_direction == "h_only":
        return crossing_dir
    vi_n = _norm(vi)
    speeds = vi_n * _norm(vj)
    sin_a = np.where(speeds > 0, hn / np.where(speeds > 0, speeds, 1.0), 0.0)
    crossing = sin_a >= p.sin_min
    if np.count_nonzero(crossing) == crossing.size:
        return crossing_dir
    head_on = ~crossing & (_dot(vi, vj) < 0.0)
    right = _starboard(vi, vi_n)
    fallback = right
    if np.count_nonzero(~crossing & ~head_on):  # overtaking
        vi_hat = _unit(vi, vi_n)
        m_perp = miss - _dot(miss, vi_hat) * vi_hat
        m_perp_n = _norm(m_perp)
        tie = np.where(si < sj, 1.0, -1.0) * right
        overtake_dir = np.where(m_perp_n > p.overtake_miss_min, -_unit(m_perp, m_perp_n), tie)
        fallback = np.where(head_on, right, overtake_dir)
    return np.where(crossing, crossing_dir, fallback)


def constrain(v_old: F64, v_des: F64, fixed_wing: Bool, p: Params) -> F64:
    """Apply the flight constraints (eq 2-4, pitch) of each UAV's type to the step v_old → v_des.

    `v_old`, `v_des`: (M, 3) m/s; returns the new (M, 3) velocities [m/s].
    """
    out = _constrain(
        np.asarray(v_old, dtype=np.float64).T, np.asarray(v_des, dtype=np.float64).T, fixed_wing, p
    )
    return np.ascontiguousarray(out.T)


def _constrain(v_old: F64, v_des: F64, fixed_wing: Bool, p: Params) -> F64:
    """`constrain` on (3, M) arrays."""
    kappa = 1.0 if p.tau_c == 0 else min(1.0, p.dt / p.tau_c)
    n_fixed = np.count_nonzero(fixed_wing)
    if n_fixed == fixed_wing.size:
        return _constrain_fixed_wing(v_old, v_des, kappa, p)
    if not n_fixed:
        return _constrain_quadrotor(v_old, v_des, kappa, p)
    out = np.empty_like(v_old)
    out[:, fixed_wing] = _constrain_fixed_wing(v_old[:, fixed_wing], v_des[:, fixed_wing], kappa, p)
    quad = ~fixed_wing
    out[:, quad] = _constrain_quadrotor(v_old[:, quad], v_des[:, quad], kappa, p)
    return out


def _turn_limited(u_old: F64, u_des: F64, kappa: float, theta_max: float) -> F64:
    """Rotate unit vectors u_old toward u_des by min(κ·α, θ_max) in their common plane (eq 4)."""
    c = np.minimum(np.maximum(_dot(u_old, u_des), -1.0), 1.0)  # clip to [−1, 1]
    cos_b: F64 | float
    sin_b: F64 | float
    if kappa == 1.0:
        # β = min(α, θ_max): compare cosines, so only IEEE-exact operations run on this path
        limit = c < math.cos(theta_max)
        cos_b, sin_b = math.cos(theta_max), math.sin(theta_max)
    else:
        alpha = np.arccos(c)
        beta = np.minimum(kappa * alpha, theta_max)
        limit = beta < alpha
        cos_b, sin_b = np.cos(beta), np.sin(beta)
    if not np.count_nonzero(limit):
        return u_des
    normal = u_des - c * u_old
    normal_n = _norm(normal)
    reversal = normal_n <= _EPS
    normal = _unit(normal, normal_n)
    if np.count_nonzero(reversal):
        normal = np.where(reversal, _starboard(u_old), normal)
    rotated = cos_b * u_old + sin_b * normal
    return np.where(limit, rotated, u_des)


def _pitch_clamped(u: F64, u_old: F64, p: Params) -> F64:
    """Clamp the flight-path angle of unit vectors to [pitch_min, pitch_max], keeping the heading."""
    too_high = u[2] > math.sin(p.pitch_max)
    too_low = u[2] < math.sin(p.pitch_min)
    bad = too_high | too_low
    if not np.count_nonzero(bad):
        return u
    zeros = np.zeros(u.shape[1])
    h = _unit(np.stack([u[0], u[1], zeros]))
    h = np.where(_norm(h) == 0, _unit(np.stack([u_old[0], u_old[1], zeros])), h)
    h = np.where(_norm(h) == 0, np.array([[1.0], [0.0], [0.0]]), h)
    cos_g = np.where(too_high, math.cos(p.pitch_max), math.cos(p.pitch_min))
    sin_g = np.where(too_high, math.sin(p.pitch_max), math.sin(p.pitch_min))
    clamped = np.stack([cos_g * h[0], cos_g * h[1], sin_g])
    return np.where(bad, clamped, u)


def _constrain_fixed_wing(v_old: F64, v_des: F64, kappa: float, p: Params) -> F64:
    """Constant cruise speed v0; turn- and pitch-limited (model.md §1.4)."""
    m = v_old.shape[1]
    both = np.concatenate((v_old, v_des), axis=1)  # one pass for the norms and units of both
    both_n = _norm(both)
    u_both = _unit(both, both_n)
    u_old = u_both[:, :m]
    u_des = np.where(both_n[m:] < _EPS, u_old, u_both[:, m:])
    u = _turn_limited(u_old, u_des, kappa, p.theta_max)
    return p.v0 * _pitch_clamped(u, u_old, p)


def _constrain_quadrotor(v_old: F64, v_des: F64, kappa: float, p: Params) -> F64:
    """Variable speed up to v0, acceleration-, turn- and pitch-limited (model.md §1.4)."""
    speed_des = _norm(v_des)
    vd = v_des * np.minimum(1.0, p.v0 / np.maximum(speed_des, _EPS))
    delta = kappa * (vd - v_old)
    dn = _norm(delta)
    cap = p.a_max * p.dt
    delta = delta * np.where(dn > cap, cap / np.where(dn > 0, dn, 1.0), 1.0)
    v = v_old + delta
    speed = _norm(v)
    old_n = _norm(v_old)
    moving = (old_n > _EPS) & (speed > _EPS)
    u_old = _unit(v_old, old_n)
    u = _turn_limited(u_old, _unit(v, speed), 1.0, p.theta_max)
    u = _pitch_clamped(u, u_old, p)
    return np.where(moving, speed * u, v)


def speed_bound(vel: F64, p: Params) -> float:
    """A speed [m/s] no UAV of velocities `vel` (M, 3) will ever exceed: the constraints are convex,
    so a UAV flies at most max(v0, its speed now); 1 % is added for rounding."""
    speeds = np.sqrt((vel * vel).sum(axis=1)) if len(vel) else np.zeros(1)
    return 1.01 * max(p.v0, float(speeds.max()))


def steps_before_arrival(goal_distance: F64, v_bound: float, p: Params) -> int:
    """Steps (≥ 1) before any swarm can be within `goal_radius`, its centroid now `goal_distance`
    [m] (per UAV, `swarm_goal_distance`) from its end point and moving at most `v_bound` [m/s].
    Both runtimes skip the arrival test meanwhile (its answer is known), while the fleet keeps its members."""
    return max(int((float(goal_distance.min()) - p.goal_radius) / (v_bound * p.dt)), 1)


def swarm_goal_distance(fleet: Fleet, inverse: I64 | None = None) -> F64:
    """Per UAV: the distance [m] from its swarm's centroid to its end point; a swarm has arrived
    when this is below `goal_radius`.

    Centroids are summed in fleet (canonical) order, so every runtime gets the same answer.
    `inverse` optionally gives each UAV's swarm as 0..S−1 (`np.unique(fleet.swarm, return_inverse=True)[1]`),
    which a caller stepping the same fleet repeatedly can compute once.
    """
    if inverse is None:
        inverse = np.unique(fleet.swarm, return_inverse=True)[1]
    count = np.bincount(inverse)  # its length is the number of swarms, max(inverse) + 1
    n_swarms = len(count)
    centroid = _sum_per_focal(inverse, fleet.pos.T, n_swarms) / count
    return _norm(centroid.take(inverse, axis=1) - fleet.goal.T)
