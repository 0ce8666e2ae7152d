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

import math
import re
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from zenswarm.params import Params

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]

_EPS: Final = 1e-9
_E_Z: Final = np.array([0.0, 0.0, 1.0])


def canonical_order(ids: list[str]) -> list[int]:
    """Indices that sort UAV ids naturally ('uav2' < 'uav10'): the neighbour order of both runtimes."""
    return sorted(range(len(ids)), key=lambda n: _natural_key(ids[n]))


def _natural_key(uav_id: str) -> tuple[tuple[int, int | str], ...]:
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


def dense_pairs(n: int, focal: I64) -> tuple[I64, I64]:
    """All ordered candidate pairs (i, j), i in `focal`, j ≠ i, sorted by (i, j)."""
    j = np.arange(n, dtype=np.int64)
    ii = np.repeat(focal, n)
    jj = np.tile(j, len(focal))
    keep = ii != jj
    return ii[keep], jj[keep]


def _norm(x: F64) -> F64:
    return np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1] + x[:, 2] * x[:, 2])


def _dot(a: F64, b: F64) -> F64:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _cross(a: F64, b: F64) -> F64:
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


def _unit(x: F64) -> F64:
    """Row-wise x/|x|, the zero vector where |x| < 1e-9 (model.md §0)."""
    n = _norm(x)
    safe = np.where(n < _EPS, 1.0, n)
    return np.where((n < _EPS)[:, None], 0.0, x / safe[:, None])


def starboard(v: F64) -> F64:
    """Horizontal right-hand side unit(v × e_z); (0, −1, 0) for (near-)vertical flight."""
    side = np.stack([v[:, 1], -v[:, 0], np.zeros(len(v))], axis=1)
    vertical = _norm(side) < 1e-6 * _norm(v)
    return np.where(vertical[:, None], np.array([0.0, -1.0, 0.0]), _unit(side))


def psi(r: F64, reach: float, r_min: float) -> F64:
    """Repulsion law ψ(r; R) = 1/√max(r, r_min) − 1/√R for r ≤ R, else 0 (eq 6)."""
    return np.where(r <= reach, 1.0 / np.sqrt(np.maximum(r, r_min)) - 1.0 / math.sqrt(reach), 0.0)


def braking_curve(r: F64, a: float, p: float) -> F64:
    """V18's braking curve D(r, a, p) (eq 8, '0 < rp' fixed): the speed that can be stopped in r."""
    rp = r * p
    out = np.where(rp < a / p, rp, np.sqrt(np.maximum(2.0 * a * r - a * a / (p * p), 0.0)))
    return np.where(r <= 0.0, 0.0, out)


def _mean_per_focal(idx: I64, values: F64, mask: Bool, n: int) -> tuple[F64, I64]:
    """Per-focal mean of `values` rows where `mask` (sequential sums in pair order); 0 if none."""
    sel = idx[mask]
    rows = values[mask]
    count = np.bincount(sel, minlength=n)
    total = np.stack([np.bincount(sel, weights=rows[:, c], minlength=n) for c in range(3)], axis=1)
    mean = total / np.where(count > 0, count, 1)[:, None]
    return mean, count


def decide(fleet: Fleet, focal: I64, pair_i: I64, pair_j: I64, latched: Bool, p: Params) -> Decision:
    """One synchronous decision step (model.md §3.7) for the `focal` UAVs of `fleet`.

    `pair_i`/`pair_j` index `fleet`; they must cover every pair within range of each focal UAV
    (a superset is fine: out-of-range pairs are filtered here) and be sorted by (i, j).
    `latched[k]` is the CPA latch of pair k from the previous step. Reads the state at n−1 only.
    """
    n = len(fleet.pos)
    pos, vel, swarm = fleet.pos, fleet.vel, fleet.swarm
    rel = pos[pair_j] - pos[pair_i]  # p_ij = p_j − p_i
    r = _norm(rel)
    same = swarm[pair_j] == swarm[pair_i]
    in_s = same & (r < p.D_safe1)
    in_r = in_s & (r < p.d_sep)
    other = ~same & (r < p.D_safe2)

    # CPA quantities (§3.1), only where needed
    vi, vj = vel[pair_i], vel[pair_j]
    v_rel = vj - vi
    vv = _dot(v_rel, v_rel)
    moving = vv >= 1e-12
    tau = np.where(moving, -_dot(rel, v_rel) / np.where(moving, vv, 1.0), np.inf)
    miss = rel + v_rel * np.where(moving, tau, 0.0)[:, None]
    d_cpa = _norm(miss)
    thr = p.d0 + np.where(latched, p.m_off, p.m_on)
    in_o = other & moving & (tau > 0.0) & (tau <= p.tau_h) & (d_cpa < thr)
    in_e = other & ~in_o & (r < p.d0) if p.inter_sep_net else np.zeros_like(in_o)
    repulse = in_r | in_e

    # repulsion (eq 5-6), mean over the interacting neighbours
    away = -rel / np.maximum(r, p.r_min)[:, None]
    f_rep = (p.k * psi(r, p.d_sep, p.r_min))[:, None] * away
    f_sep, _ = _mean_per_focal(pair_i, f_rep, repulse, n)

    # alignment (eq 7-10) and cohesion (eq 11) over same-swarm neighbours within D_safe1
    if p.alignment_mode == "plain":
        a_ij = v_rel
    else:
        speed_rel = np.sqrt(vv)
        v_allowed = np.maximum(p.v_tor, braking_curve(r - p.r0_tor, p.a_tor, p.k_tor))
        excess = speed_rel - v_allowed
        gain = np.where(excess > 0.0, p.C_tor * excess / np.where(speed_rel > 0, speed_rel, 1.0), 0.0)
        a_ij = gain[:, None] * v_rel
    f_ali, _ = _mean_per_focal(pair_i, a_ij, in_s, n)
    f_cen, _ = _mean_per_focal(pair_i, rel, in_s, n)

    # inter-swarm CPA force (§3.3-3.4)
    e_dir = _cpa_direction(rel, vi, vj, miss, swarm[pair_i], swarm[pair_j], p)
    magnitude = p.k_cpa_effective * psi(r, p.D_safe2, p.r_min)
    if p.cpa_magnitude == "eq32_literal":
        h = _cross(vi, vj)
        hn = _norm(h)
        sin_a = hn / np.maximum(_norm(vi) * _norm(vj), _EPS)
        d_line = np.abs(_dot(h, rel)) / np.maximum(hn, _EPS)
        magnitude = magnitude * sin_a * d_line / np.maximum(r, p.r_min)
    f_cpa, n_threats = _mean_per_focal(pair_i, magnitude[:, None] * e_dir, in_o, n)

    # target (eq 12) and combination (eq 15, Algorithm 1)
    own_pos, own_vel = pos[focal], vel[focal]
    to_goal = fleet.goal[focal] - own_pos
    f_tar = _unit(to_goal) if p.target_mode == "unit" else to_goal
    f_sep, f_cpa, f_ali, f_cen = f_sep[focal], f_cpa[focal], f_ali[focal], f_cen[focal]
    threats = n_threats[focal]
    v_des = p.w1 * (f_sep + f_cpa) + p.w2 * f_ali + p.w3 * f_cen + p.w4 * f_tar
    if p.combine == "exclusive":
        v_des = np.where((threats > 0)[:, None], own_vel + p.w1 * (f_sep + f_cpa), v_des)

    new_vel = constrain(own_vel, v_des, fleet.fixed_wing[focal], p)
    return Decision(vel=new_vel, latched=in_o, threats=threats.astype(np.int64))


def _cpa_direction(rel: F64, vi: F64, vj: F64, miss: F64, si: I64, sj: I64, p: Params) -> F64:
    """Avoidance direction ê_ij of eq 32 with the corrected sign and the §3.3 fallbacks."""
    h = _cross(vi, vj)
    hn = _norm(h)
    h_hat = h / np.where(hn > 0, hn, 1.0)[:, None]
    side = np.where(_dot(h, rel) >= 0.0, -1.0, 1.0)[:, None]
    crossing_dir = side * h_hat
    if p.cpa_direction == "h_only":
        return crossing_dir
    speeds = _norm(vi) * _norm(vj)
    sin_a = np.where(speeds > 0, hn / np.where(speeds > 0, speeds, 1.0), 0.0)
    crossing = sin_a >= p.sin_min
    head_on = ~crossing & (_dot(vi, vj) < 0.0)
    right = starboard(vi)
    vi_hat = _unit(vi)
    m_perp = miss - _dot(miss, vi_hat)[:, None] * vi_hat
    tie = np.where(si < sj, 1.0, -1.0)[:, None] * right
    overtake_dir = np.where((_norm(m_perp) > p.overtake_miss_min)[:, None], -_unit(m_perp), tie)
    return np.where(crossing[:, None], crossing_dir, np.where(head_on[:, None], right, overtake_dir))


def constrain(v_old: F64, v_des: F64, fixed_wing: Bool, p: Params) -> F64:
    """Apply the flight constraints (eq 2-4, pitch) of each UAV's type to the step v_old → v_des."""
    kappa = 1.0 if p.tau_c == 0 else min(1.0, p.dt / p.tau_c)
    out = np.empty_like(v_old)
    if fixed_wing.any():
        out[fixed_wing] = _constrain_fixed_wing(v_old[fixed_wing], v_des[fixed_wing], kappa, p)
    quad = ~fixed_wing
    if quad.any():
        out[quad] = _constrain_quadrotor(v_old[quad], v_des[quad], kappa, p)
    return out


def _turn_limited(u_old: F64, u_des: F64, kappa: float, theta_max: float) -> F64:
    """Rotate unit vectors u_old toward u_des by min(κ·α, θ_max) in their common plane (eq 4)."""
    c = np.clip(_dot(u_old, u_des), -1.0, 1.0)
    if kappa == 1.0:
        # β = min(α, θ_max): compare cosines, so only IEEE-exact operations run on this path
        limit = c < math.cos(theta_max)
        cos_b = np.full(len(c), math.cos(theta_max))
        sin_b = np.full(len(c), math.sin(theta_max))
    else:
        alpha = np.arccos(c)
        beta = np.minimum(kappa * alpha, theta_max)
        limit = beta < alpha
        cos_b, sin_b = np.cos(beta), np.sin(beta)
    normal = u_des - c[:, None] * u_old
    reversal = _norm(normal) <= _EPS
    normal = np.where(reversal[:, None], starboard(u_old), _unit(normal))
    rotated = cos_b[:, None] * u_old + sin_b[:, None] * normal
    return np.where(limit[:, None], rotated, u_des)


def _pitch_clamped(u: F64, u_old: F64, p: Params) -> F64:
    """Clamp the flight-path angle of unit vectors to [pitch_min, pitch_max], keeping the heading."""
    too_high = u[:, 2] > math.sin(p.pitch_max)
    too_low = u[:, 2] < math.sin(p.pitch_min)
    bad = too_high | too_low
    if not bad.any():
        return u
    horiz = np.stack([u[:, 0], u[:, 1], np.zeros(len(u))], axis=1)
    old_h = np.stack([u_old[:, 0], u_old[:, 1], np.zeros(len(u))], axis=1)
    h = _unit(horiz)
    h = np.where((_norm(h) == 0)[:, None], _unit(old_h), h)
    h = np.where((_norm(h) == 0)[:, None], np.array([1.0, 0.0, 0.0]), h)
    gamma = np.where(too_high, p.pitch_max, p.pitch_min)
    cos_g = np.where(too_high, math.cos(p.pitch_max), math.cos(p.pitch_min))
    sin_g = np.where(too_high, math.sin(p.pitch_max), math.sin(p.pitch_min))
    del gamma
    clamped = np.stack([cos_g * h[:, 0], cos_g * h[:, 1], sin_g], axis=1)
    return np.where(bad[:, None], clamped, u)


def _constrain_fixed_wing(v_old: F64, v_des: F64, kappa: float, p: Params) -> F64:
    """Constant cruise speed v0; turn- and pitch-limited (model.md §1.4)."""
    u_old = _unit(v_old)
    u_des = np.where((_norm(v_des) < _EPS)[:, None], u_old, _unit(v_des))
    u = _turn_limited(u_old, u_des, kappa, p.theta_max)
    return p.v0 * _pitch_clamped(u, u_old, p)


def _constrain_quadrotor(v_old: F64, v_des: F64, kappa: float, p: Params) -> F64:
    """Variable speed up to v0, acceleration-, turn- and pitch-limited (model.md §1.4)."""
    speed_des = _norm(v_des)
    vd = v_des * np.minimum(1.0, p.v0 / np.maximum(speed_des, _EPS))[:, None]
    delta = kappa * (vd - v_old)
    dn = _norm(delta)
    cap = p.a_max * p.dt
    delta = delta * np.where(dn > cap, cap / np.where(dn > 0, dn, 1.0), 1.0)[:, None]
    v = v_old + delta
    speed = _norm(v)
    moving = (_norm(v_old) > _EPS) & (speed > _EPS)
    u_old = _unit(v_old)
    u = _turn_limited(u_old, _unit(v), 1.0, p.theta_max)
    u = _pitch_clamped(u, u_old, p)
    return np.where(moving[:, None], speed[:, None] * u, v)


def swarm_arrived(fleet: Fleet, p: Params) -> Bool:
    """Per UAV: whether its swarm's centroid is within `goal_radius` of the swarm's end point.

    Centroids are summed in fleet (canonical) order, so every runtime gets the same answer.
    """
    codes, inverse = np.unique(fleet.swarm, return_inverse=True)
    count = np.bincount(inverse, minlength=len(codes))
    centroid = (
        np.stack(
            [np.bincount(inverse, weights=fleet.pos[:, c], minlength=len(codes)) for c in range(3)], axis=1
        )
        / count[:, None]
    )
    dist = _norm(centroid[inverse] - fleet.goal)
    return np.asarray(dist < p.goal_radius)
