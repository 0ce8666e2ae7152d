"""numba kernels of the compiled step (`zenswarm.compiled`): scalar transcriptions of the NumPy model.

Each `_name` mirrors the NumPy function of that name (module given in its docstring) with the same
operand order; vectors are 3 scalars or a row of an (K, 3) array. Per-focal sums start from 0.0
and add in pair order (as `np.bincount`). Compiled with fastmath off (the default) and cached on
disk. Only `zenswarm.compiled` imports this module.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from zenswarm.kernel_layout import (
    I_AIM_SWARM,
    I_EQ32,
    I_EXCLUSIVE,
    I_FRICTION,
    I_H_ONLY,
    I_HAS_AGE,
    I_KEEPS_VELOCITY,
    I_MATE_FREE,
    I_NET,
    I_RULE,
    I_UNIT_TARGET,
    S_A_MAX,
    S_BRAKE_2A,
    S_BRAKE_KNEE,
    S_BRAKE_OFFSET,
    S_C_TOR,
    S_COS_PMAX,
    S_COS_PMIN,
    S_COS_THETA,
    S_D0,
    S_D_SAFE1,
    S_D_SAFE2,
    S_D_SEP,
    S_DT,
    S_HULL,
    S_INV_SQRT_DSAFE2,
    S_INV_SQRT_DSEP,
    S_K_AGE,
    S_K_MATE,
    S_K_NOISE,
    S_K_TOR,
    S_K_UNSAFE,
    S_KAPPA,
    S_MATE_HORIZON,
    S_MATE_RADIUS,
    S_MATE_WANT,
    S_MAX_AGE,
    S_OFF,
    S_OMEGA,
    S_ON,
    S_OVERTAKE,
    S_R0_TOR,
    S_R_MIN,
    S_SAFE_D,
    S_SIGMA,
    S_SIN_MIN,
    S_SIN_PMAX,
    S_SIN_PMIN,
    S_SIN_THETA,
    S_TAU_H,
    S_THETA_MAX,
    S_V0,
    S_V_TOR,
    S_W_DEV,
    S_W_SMOOTH,
    S_W_UNSAFE,
)

EPS = 1e-9
N_EXTRA = 2

jit = nb.njit(cache=True, fastmath=False, nogil=True)
inline = nb.njit(cache=True, fastmath=False, nogil=True, inline="always")
vectorised = nb.njit(  # type: ignore[call-overload]  # numba's `_nrt` option is not in its stubs
    cache=True, fastmath=False, nogil=True, error_model="numpy", _nrt=False
)
"""`jit` for a kernel whose loops over the vo grid LLVM should vectorise: a float division by zero
gives inf or NaN, as in NumPy, instead of raising ZeroDivisionError, whose check in every iteration
is an exit from the loop that keeps LLVM from vectorising it (the shipped parameters divide by
nothing that can be 0 there). Without numba's reference counting (`_nrt=False`): such a kernel
allocates nothing and its caller holds every array it gets for the whole call, so the counts would
only cost: each array argument and each view (a row of a buffer) is an atomic increment and
decrement, which numba's pruning does not remove in a function this large; in `_vo` they were
about 40 % of the vo step of a UAV without a threat (an allocation there fails to compile)."""


@inline
def _max(a, b):  # type: ignore[no-untyped-def]
    """np.maximum (NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@inline
def _min(a, b):  # type: ignore[no-untyped-def]
    """np.minimum (NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


@inline
def _search(a, v, right):  # type: ignore[no-untyped-def]
    """np.searchsorted(a, v, side="right" if right else "left") for a sorted 1-d array."""
    lo = 0
    hi = len(a)
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < v or (right and a[mid] == v):
            lo = mid + 1
        else:
            hi = mid
    return lo


@inline
def _row_starts(pair_i, n):  # type: ignore[no-untyped-def]
    """Where each UAV's pairs start in the sorted `pair_i` (n + 1 entries; UAV i's are
    start[i]..start[i + 1]): np.searchsorted of every i at once, in one pass."""
    start = np.zeros(n + 1, dtype=np.int64)
    for k in range(len(pair_i)):
        start[pair_i[k] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    return start


@inline
def _dot(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    """zenswarm.vectors.dot: products summed left to right."""
    return a0 * b0 + a1 * b1 + a2 * b2


@inline
def _norm(x0, x1, x2):  # type: ignore[no-untyped-def]
    """zenswarm.vectors.norm."""
    return math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


@inline
def _unit(x0, x1, x2, n):  # type: ignore[no-untyped-def]
    """zenswarm.vectors.unit with |x| = n given."""
    if n < EPS:
        return 0.0, 0.0, 0.0
    return x0 / n, x1 / n, x2 / n


@inline
def _starboard_of(v0, v1, v2, v_n):  # type: ignore[no-untyped-def]
    """zenswarm.vectors.starboard_of with |v| = v_n given."""
    s0 = v1
    s1 = -v0
    s2 = 0.0
    side_n = _norm(s0, s1, s2)
    if side_n < 1e-6 * v_n:
        s = -1.0 if v2 < 0.0 else 1.0
        return 0.0 * s, -1.0 * s, 0.0 * s
    return _unit(s0, s1, s2, side_n)


@inline
def _cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    """zenswarm.vectors.cross."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@inline
def _psi(r, reach, inv_sqrt_reach, r_min):  # type: ignore[no-untyped-def]
    """zenswarm.laws.psi."""
    if r <= reach:
        return 1.0 / math.sqrt(_max(r, r_min)) - inv_sqrt_reach
    return 0.0


@inline
def _braking_curve(r, p, knee, offset, two_a):  # type: ignore[no-untyped-def]
    """zenswarm.laws.braking_curve (knee = a/p, offset = a²/p², two_a = 2a)."""
    rp = r * p
    out = rp if rp < knee else math.sqrt(_max(two_a * r - offset, 0.0))
    if r <= 0.0:
        return 0.0
    return out


# -- constraints (zenswarm.constraints) ----------------------------------------------------------


@inline
def _turn_limited(o0, o1, o2, d0, d1, d2, kappa, theta_max, cos_t, sin_t):  # type: ignore[no-untyped-def]
    """zenswarm.constraints._turn_limited for one unit pair u_old = o, u_des = d."""
    c = _min(_max(_dot(o0, o1, o2, d0, d1, d2), -1.0), 1.0)
    if kappa == 1.0:
        limit = c < cos_t
        cos_b = cos_t
        sin_b = sin_t
    else:
        alpha = math.acos(c)
        beta = _min(kappa * alpha, theta_max)
        limit = beta < alpha
        cos_b = math.cos(beta)
        sin_b = math.sin(beta)
    if not limit:
        return d0, d1, d2
    n0 = d0 - c * o0
    n1 = d1 - c * o1
    n2 = d2 - c * o2
    nn = _norm(n0, n1, n2)
    n0, n1, n2 = _unit(n0, n1, n2, nn)
    if nn <= EPS:
        n0, n1, n2 = _starboard_of(o0, o1, o2, _norm(o0, o1, o2))
    return cos_b * o0 + sin_b * n0, cos_b * o1 + sin_b * n1, cos_b * o2 + sin_b * n2


@inline
def _pitch_clamped(u0, u1, u2, o0, o1, o2, sc):  # type: ignore[no-untyped-def]
    """zenswarm.constraints._pitch_clamped."""
    too_high = u2 > sc[S_SIN_PMAX]
    too_low = u2 < sc[S_SIN_PMIN]
    if not (too_high or too_low):
        return u0, u1, u2
    h0, h1, h2 = _unit(u0, u1, 0.0, _norm(u0, u1, 0.0))
    if _norm(h0, h1, h2) == 0:
        h0, h1, h2 = _unit(o0, o1, 0.0, _norm(o0, o1, 0.0))
    if _norm(h0, h1, h2) == 0:
        h0, h1, h2 = 1.0, 0.0, 0.0
    cos_g = sc[S_COS_PMAX] if too_high else sc[S_COS_PMIN]
    sin_g = sc[S_SIN_PMAX] if too_high else sc[S_SIN_PMIN]
    return cos_g * h0, cos_g * h1, sin_g


@inline
def _constrain(fixed, o0, o1, o2, d0, d1, d2, sc):  # type: ignore[no-untyped-def]
    """zenswarm.constraints.constrain_cols for one UAV: v_old = o, v_des = d."""
    kappa = sc[S_KAPPA]
    v0 = sc[S_V0]
    if fixed:  # _constrain_fixed_wing
        on = _norm(o0, o1, o2)
        dn = _norm(d0, d1, d2)
        a0, a1, a2 = _unit(o0, o1, o2, on)
        if dn < EPS:
            b0, b1, b2 = a0, a1, a2
        else:
            b0, b1, b2 = _unit(d0, d1, d2, dn)
        u0, u1, u2 = _turn_limited(
            a0, a1, a2, b0, b1, b2, kappa, sc[S_THETA_MAX], sc[S_COS_THETA], sc[S_SIN_THETA]
        )
        u0, u1, u2 = _pitch_clamped(u0, u1, u2, a0, a1, a2, sc)
        return v0 * u0, v0 * u1, v0 * u2
    # _constrain_quadrotor
    speed_des = _norm(d0, d1, d2)
    f = _min(1.0, v0 / _max(speed_des, EPS))
    e0 = kappa * (d0 * f - o0)
    e1 = kappa * (d1 * f - o1)
    e2 = kappa * (d2 * f - o2)
    en = _norm(e0, e1, e2)
    cap = sc[S_A_MAX] * sc[S_DT]
    g = cap / (en if en > 0 else 1.0) if en > cap else 1.0
    e0, e1, e2 = e0 * g, e1 * g, e2 * g
    v0_, v1_, v2_ = o0 + e0, o1 + e1, o2 + e2
    speed = _norm(v0_, v1_, v2_)
    old_n = _norm(o0, o1, o2)
    a0, a1, a2 = _unit(o0, o1, o2, old_n)
    b0, b1, b2 = _unit(v0_, v1_, v2_, speed)
    u0, u1, u2 = _turn_limited(a0, a1, a2, b0, b1, b2, 1.0, sc[S_THETA_MAX], sc[S_COS_THETA], sc[S_SIN_THETA])
    u0, u1, u2 = _pitch_clamped(u0, u1, u2, a0, a1, a2, sc)
    if old_n > EPS and speed > EPS:
        return speed * u0, speed * u1, speed * u2
    return v0_, v1_, v2_


# -- the vo rule (zenswarm.avoidance.vo) ---------------------------------------------------------


@inline
def _acos_approx(c):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.vo.acos_approx."""
    x = abs(c)
    poly = 1.5707288 + x * (-0.2121144 + x * (0.0742610 + x * -0.0187293))
    a = math.sqrt(_max(1.0 - x, 0.0)) * poly
    return math.pi - a if c < 0.0 else a


@inline
def _turn_time(cos_turn, vu, fw, speed2, sc):  # type: ignore[no-untyped-def]
    """`turn_time` of zenswarm.avoidance.vo.select."""
    return _turn_time_of(cos_turn, vu, fw, speed2, sc[S_V0], sc[S_OMEGA], sc[S_A_MAX], sc[S_TAU_H])


@inline
def _turn_time_of(cos_turn, vu, fw, speed2, v0, omega, a_max, horizon):  # type: ignore[no-untyped-def]
    """`_turn_time` with the scalars given (a loop over candidates keeps them in registers); the
    quadrotor's time is a select, not a branch, which LLVM vectorises."""
    t = _acos_approx(_min(_max(cos_turn, -1.0), 1.0)) / omega
    dv = math.sqrt(_max(speed2 - 2.0 * vu + v0 * v0, 0.0))
    t_quad = _max(t, dv / a_max)
    return _min(t if fw else t_quad, horizon)


@inline
def _seg_min2(pp, pr, rr, t_end):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.vo._seg_min2."""
    t = -pr / rr if rr > 1e-12 else 0.0
    t = _min(_max(t, 0.0), t_end)
    return pp + t * (2.0 * pr + t * rr)


@inline
def _miss2(pp, pw, pb, ww, wb, bb, pu, wu, bu, uu, turn, horizon):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.vo.miss2."""
    pr1 = pw - 0.5 * pu
    rr1 = ww - wu + 0.25 * uu
    d1 = _seg_min2(pp, pr1, rr1, turn)
    p1p1 = pp + turn * (2.0 * pr1 + turn * rr1)
    r1r2 = wb - wu - 0.5 * bu + 0.5 * uu
    p1r2 = (pb - pu) + turn * r1r2
    rr2 = bb - 2.0 * bu + uu
    d2 = _seg_min2(p1p1, p1r2, rr2, horizon - turn)
    return _max(_min(d1, d2), 0.0)


BAND = 0.3
"""The first band of the vo grid's base costs computed in `_vo` (the bands then grow 4× each)."""


@inline
def _band_misses(  # type: ignore[no-untyped-def]
    scratch, used, idx, n_b, a_c, b_c, g_c, turning, cands, h0, h1, h2, q0, q1, q2, v0, uu, horizon, has_age
):
    """The joint miss μ (min over the `used` checked pairs; with ages, min of √μ² − e_j; without, μ²)
    of the grid candidates idx[:n_b] into cands[8][:n_b]: their constants copied into contiguous
    rows of `cands` first, then their turn times computed there (only a band's candidates need one;
    `turning` = the focal's vi·h, vi·l, v_i,z, the cosine's denominator, moving, fixed wing, |v_i|²,
    ω, a_max), so the loops over them have no data-dependent branch and few arrays, and LLVM
    vectorises them (4 lanes of the same IEEE operations as the scalar code)."""
    ca, cb, cg, ct, cm = cands[4], cands[5], cands[6], cands[7], cands[8]
    vi_h, vi_l, vi2, den, moving, fw, speed2, omega, a_max = turning
    for t in range(n_b):
        e = idx[t]
        ca[t] = a_c[e]
        cb[t] = b_c[e]
        cg[t] = g_c[e]
        cm[t] = np.inf
    for t in range(n_b):
        vu = v0 * (vi_h * ca[t] + vi_l * cb[t] + vi2 * cg[t])
        c_t = vu / den if moving else 1.0
        ct[t] = _turn_time_of(c_t, vu, fw, speed2, v0, omega, a_max, horizon)
    for s in range(used):
        row = scratch[s]
        pp, pw, pb, ww, wb, bb = row[0], row[1], row[2], row[3], row[4], row[5]
        r0, r1, r2 = row[6], row[7], row[8]
        w0, w1, w2 = row[9], row[10], row[11]
        b0, b1, b2 = row[12], row[13], row[14]
        allow = row[15]
        rh = _dot(r0, r1, r2, h0, h1, h2)
        rl = _dot(r0, r1, r2, q0, q1, q2)
        wh = _dot(w0, w1, w2, h0, h1, h2)
        wl = _dot(w0, w1, w2, q0, q1, q2)
        bh = _dot(b0, b1, b2, h0, h1, h2)
        bl = _dot(b0, b1, b2, q0, q1, q2)
        if has_age:
            for t in range(n_b):
                pu = v0 * (rh * ca[t] + rl * cb[t] + r2 * cg[t])
                wu = v0 * (wh * ca[t] + wl * cb[t] + w2 * cg[t])
                bu = v0 * (bh * ca[t] + bl * cb[t] + b2 * cg[t])
                m2 = _miss2(pp, pw, pb, ww, wb, bb, pu, wu, bu, uu, ct[t], horizon)
                cm[t] = _min(cm[t], math.sqrt(m2) - allow)
        else:
            for t in range(n_b):
                pu = v0 * (rh * ca[t] + rl * cb[t] + r2 * cg[t])
                wu = v0 * (wh * ca[t] + wl * cb[t] + w2 * cg[t])
                bu = v0 * (bh * ca[t] + bl * cb[t] + b2 * cg[t])
                m2 = _miss2(pp, pw, pb, ww, wb, bb, pu, wu, bu, uu, ct[t], horizon)
                cm[t] = _min(cm[t], m2)
    if not has_age:
        for t in range(n_b):
            cm[t] = math.sqrt(cm[t])


@inline
def _band_mates(mates, n_mates, n_b, cands, h0, h1, h2, q0, q1, q2, v0, uu, horizon):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.vo.mate_shortfall for the band's grid candidates (their constants and turn
    times in cands[4..7], from `_band_misses`) into cands[9][:n_b]: the largest shortfall [m] over the
    `n_mates` mate rows of max(0, want − μ_im(u)), μ_im over `horizon` (the mate horizon), from 0.0."""
    ca, cb, cg, ct, cs = cands[4], cands[5], cands[6], cands[7], cands[9]
    for t in range(n_b):
        cs[t] = 0.0
    for s in range(n_mates):
        row = mates[s]
        pp, pw, pb, ww, wb, bb = row[0], row[1], row[2], row[3], row[4], row[5]
        r0, r1, r2 = row[6], row[7], row[8]
        w0, w1, w2 = row[9], row[10], row[11]
        b0, b1, b2 = row[12], row[13], row[14]
        want = row[15]
        rh = _dot(r0, r1, r2, h0, h1, h2)
        rl = _dot(r0, r1, r2, q0, q1, q2)
        wh = _dot(w0, w1, w2, h0, h1, h2)
        wl = _dot(w0, w1, w2, q0, q1, q2)
        bh = _dot(b0, b1, b2, h0, h1, h2)
        bl = _dot(b0, b1, b2, q0, q1, q2)
        for t in range(n_b):
            pu = v0 * (rh * ca[t] + rl * cb[t] + r2 * cg[t])
            wu = v0 * (wh * ca[t] + wl * cb[t] + w2 * cg[t])
            bu = v0 * (bh * ca[t] + bl * cb[t] + b2 * cg[t])
            m2 = _miss2(pp, pw, pb, ww, wb, bb, pu, wu, bu, uu, _min(ct[t], horizon), horizon)
            cs[t] = _max(cs[t], _max(want - math.sqrt(m2), 0.0))


@vectorised
def _vo(  # type: ignore[no-untyped-def]
    a,
    b,
    i,
    vel,
    fixed_wing,
    age,
    pair_j,
    other,
    diff,
    latched,
    out_latched,
    g,
    sc,
    ic,
    a_c,
    b_c,
    g_c,
    const,
    work,
    swarm,
    r,
):
    """zenswarm.avoidance.vo.select for focal UAV i (pairs a..b): (direction, threats).

    pair_j, latched and out_latched are the fleet's (pair k at k); other, diff and r the focal's own
    rows (pair k at k − a: `decide_into`'s buffers; passing the whole arrays, not slices a:b, makes
    no view per call). `g` is the focal's aim direction ĝ (3,); `other` flags its pairs of other
    swarms within D_safe2;
    `work` holds reused buffers: (10, candidates) per candidate (turn, base cost, the totals of 0
    and 1, and a band's constants, misses and mate shortfalls), (≥ checked pairs, 16) per checked
    pair, a band's candidate indices, and (≥ mates, 16) per mate of the mate guard (step 8: p·p,
    p·w, p·b, w·w, w·b, b·b, the vectors rel, w, v_m, and min(d0 + mate_margin, r)).
    """
    v0 = sc[S_V0]
    horizon = sc[S_TAU_H]
    vi0, vi1, vi2 = vel[i, 0], vel[i, 1], vel[i, 2]
    vi_n = math.sqrt(_dot(vi0, vi1, vi2, vi0, vi1, vi2))
    moving = vi_n > EPS
    dn = vi_n if moving else 1.0
    vh0, vh1, vh2 = vi0 / dn, vi1 / dn, vi2 / dn
    up0, up1, up2 = v0 * g[0], v0 * g[1], v0 * g[2]
    fw = fixed_wing[i]
    has_age = ic[I_HAS_AGE] != 0
    omega = sc[S_OMEGA]
    # per pair: p·p, p·w, p·b, w·w, w·b, b·b, and the vectors rel, w, v_j, and the allowance
    scratch = work[1]
    vu_pref = _dot(vi0, vi1, vi2, up0, up1, up2)
    cos_pref = vu_pref / ((vi_n if moving else 1.0) * v0) if moving else 1.0
    t_pref = _turn_time(cos_pref, vu_pref, fw, vi_n * vi_n, sc)
    threats = 0
    used = 0
    hull = sc[S_HULL]
    for k in range(a, b):
        t = k - a
        if not other[t]:
            continue
        j = pair_j[k]
        if has_age and age[j] > sc[S_MAX_AGE]:  # a state older than max_age: not the rule's (step 6)
            continue
        b0, b1, b2 = vel[j, 0], vel[j, 1], vel[j, 2]
        w0, w1, w2 = b0 - 0.5 * vi0, b1 - 0.5 * vi1, b2 - 0.5 * vi2
        ww = _dot(w0, w1, w2, w0, w1, w2)
        wb = _dot(w0, w1, w2, b0, b1, b2)
        bb = _dot(b0, b1, b2, b0, b1, b2)
        allow = 0.0
        thr = sc[S_D0] + (sc[S_OFF] if latched[k] else sc[S_ON])
        if has_age:  # stale_allowance
            ag = age[j]
            if ag > 0.0:
                rate = math.sqrt(bb) * omega if fixed_wing[j] else sc[S_A_MAX]
                allow = sc[S_K_AGE] * (rate * (0.5 * ag * ag)) + sc[S_K_NOISE] * sc[S_SIGMA]
            thr = thr + allow
        # hull_pairs: (i, j) itself (km = -1), then (m, j) for each mate m of i in pair order
        short = 0.0
        for km in range(a - 1, b):
            if km >= a:
                if hull <= 0.0:
                    break
                if swarm[pair_j[km]] != swarm[i] or not r[km - a] < hull:
                    continue
                r0, r1, r2 = (
                    diff[t, 3] - diff[km - a, 3],
                    diff[t, 4] - diff[km - a, 4],
                    diff[t, 5] - diff[km - a, 5],
                )
            else:
                r0, r1, r2 = diff[t, 3], diff[t, 4], diff[t, 5]
            pp = _dot(r0, r1, r2, r0, r1, r2)
            pw = _dot(r0, r1, r2, w0, w1, w2)
            pb = _dot(r0, r1, r2, b0, b1, b2)
            mu2 = _miss2(
                pp,
                pw,
                pb,
                ww,
                wb,
                bb,
                _dot(r0, r1, r2, up0, up1, up2),
                _dot(w0, w1, w2, up0, up1, up2),
                _dot(b0, b1, b2, up0, up1, up2),
                v0 * v0,
                t_pref,
                horizon,
            )
            sh = mu2 - thr * thr
            short = sh if km < a else _min(short, sh)
            row = scratch[used]
            row[0], row[1], row[2], row[3], row[4], row[5] = pp, pw, pb, ww, wb, bb
            row[6], row[7], row[8] = r0, r1, r2
            row[9], row[10], row[11] = w0, w1, w2
            row[12], row[13], row[14] = b0, b1, b2
            row[15] = allow
            used += 1
        if short < 0.0:
            out_latched[k] = True
            threats += 1
    # the mate guard (step 8): the focal's mates (same swarm, within mate_radius) in pair order,
    # as the reference's `guard_mates`; with mate_free, a UAV without threats chooses when its
    # preferred velocity closes one (`mate_closing`)
    k_mate = sc[S_K_MATE]
    guarded = k_mate > 0.0
    choosing = threats > 0
    n_mates = 0
    mates = work[3]
    m_h = sc[S_MATE_HORIZON]
    if guarded and (choosing or ic[I_MATE_FREE] != 0):
        m_radius, m_want = sc[S_MATE_RADIUS], sc[S_MATE_WANT]
        for k in range(a, b):
            j = pair_j[k]
            t = k - a
            if swarm[j] != swarm[i] or not r[t] < m_radius:
                continue
            r0, r1, r2 = diff[t, 3], diff[t, 4], diff[t, 5]
            b0, b1, b2 = vel[j, 0], vel[j, 1], vel[j, 2]
            w0, w1, w2 = b0 - 0.5 * vi0, b1 - 0.5 * vi1, b2 - 0.5 * vi2
            pp = _dot(r0, r1, r2, r0, r1, r2)
            row = mates[n_mates]
            row[0], row[1], row[2] = pp, _dot(r0, r1, r2, w0, w1, w2), _dot(r0, r1, r2, b0, b1, b2)
            row[3], row[4] = _dot(w0, w1, w2, w0, w1, w2), _dot(w0, w1, w2, b0, b1, b2)
            row[5] = _dot(b0, b1, b2, b0, b1, b2)
            row[6], row[7], row[8] = r0, r1, r2
            row[9], row[10], row[11] = w0, w1, w2
            row[12], row[13], row[14] = b0, b1, b2
            row[15] = _min(m_want, math.sqrt(pp))
            n_mates += 1
        if not choosing:
            t_m = _min(t_pref, m_h)
            for s in range(n_mates):
                row = mates[s]
                mu2 = _miss2(
                    row[0],
                    row[1],
                    row[2],
                    row[3],
                    row[4],
                    row[5],
                    _dot(row[6], row[7], row[8], up0, up1, up2),
                    _dot(row[9], row[10], row[11], up0, up1, up2),
                    _dot(row[12], row[13], row[14], up0, up1, up2),
                    v0 * v0,
                    t_m,
                    m_h,
                )
                if math.sqrt(mu2) < row[15]:
                    choosing = True
                    break
    if not choosing:
        return g[0], g[1], g[2], 0

    # 2) joint selection against all the focal's other-swarm pairs
    h0, h1 = g[0], g[1]
    h_n = math.sqrt(_dot(h0, h1, 0.0, h0, h1, 0.0))
    v_hn = math.sqrt(_dot(vh0, vh1, 0.0, vh0, vh1, 0.0))
    if h_n > 1e-6:
        h0, h1, h2 = h0 / h_n, h1 / h_n, 0.0 / h_n
    elif v_hn > 1e-6:
        h0, h1, h2 = vh0 / v_hn, vh1 / v_hn, 0.0 / v_hn
    else:
        h0, h1, h2 = 1.0, 0.0, 0.0
    q0, q1, q2 = -h1, h0, 0.0  # port
    if moving:
        c0, c1, c2 = vh0, vh1, vh2
    else:
        c0, c1, c2 = g[0], g[1], g[2]
    n_c = N_EXTRA + len(a_c)

    # focal terms per candidate: x·u for x = v_i and x = ĝ
    vi_h = _dot(vi0, vi1, vi2, h0, h1, h2)
    vi_l = _dot(vi0, vi1, vi2, q0, q1, q2)
    g_h = _dot(g[0], g[1], g[2], h0, h1, h2)
    g_l = _dot(g[0], g[1], g[2], q0, q1, q2)
    vn = vi_n
    cands = work[0]
    turn = cands[1]
    cost = cands[2]
    g0, g1, g2 = g[0], g[1], g[2]
    speed2 = vn * vn
    den = (vn if moving else 1.0) * v0
    a_max, w_dev, w_smooth = sc[S_A_MAX], sc[S_W_DEV], sc[S_W_SMOOTH]
    for c in range(N_EXTRA):
        if c == 0:
            vu = _dot(vi0, vi1, vi2, up0, up1, up2)
            gu = _dot(g0, g1, g2, up0, up1, up2)
        else:
            vu = v0 * _dot(vi0, vi1, vi2, c0, c1, c2)
            gu = v0 * _dot(g0, g1, g2, c0, c1, c2)
        ct = vu / den if moving else 1.0
        turn[c] = _turn_time_of(ct, vu, fw, speed2, v0, omega, a_max, horizon)
        dev = 1.0 - gu / v0
        cost[c] = w_dev * dev + w_smooth * (1.0 - ct) + const[c]
    # the grid's base costs, in a loop without data-dependent branches and with few enough arrays
    # for LLVM's alias checks, so that it vectorises it (the turn times: by band, `_band_misses`)
    n_g = len(a_c)
    for e in range(n_g):
        vu = v0 * (vi_h * a_c[e] + vi_l * b_c[e] + vi2 * g_c[e])
        gu = v0 * (g_h * a_c[e] + g_l * b_c[e] + g2 * g_c[e])
        ct = vu / den if moving else 1.0
        dev = 1.0 - gu / v0
        cost[N_EXTRA + e] = w_dev * dev + w_smooth * (1.0 - ct) + const[N_EXTRA + e]

    # pair terms: the joint miss of candidates 0 and 1 (from +inf, which `_min` of a miss leaves as
    # the miss: the reference's minimum over the rows; min is exact, so its order does not matter)
    mu = cands[3]
    mu[0] = np.inf
    mu[1] = np.inf
    uu = v0 * v0
    for s in range(used):
        row = scratch[s]
        for c in range(N_EXTRA):
            if c == 0:
                pu = _dot(row[6], row[7], row[8], up0, up1, up2)
                wu = _dot(row[9], row[10], row[11], up0, up1, up2)
                bu = _dot(row[12], row[13], row[14], up0, up1, up2)
            else:
                pu = v0 * _dot(row[6], row[7], row[8], c0, c1, c2)
                wu = v0 * _dot(row[9], row[10], row[11], c0, c1, c2)
                bu = v0 * _dot(row[12], row[13], row[14], c0, c1, c2)
            m2 = _miss2(row[0], row[1], row[2], row[3], row[4], row[5], pu, wu, bu, uu, turn[c], horizon)
            if has_age:
                m2 = math.sqrt(m2) - row[15]
            mu[c] = _min(mu[c], m2)
    safe_d = sc[S_SAFE_D]
    w_unsafe, k_unsafe = sc[S_W_UNSAFE], sc[S_K_UNSAFE]
    for c in range(N_EXTRA):
        m = mu[c] if has_age else math.sqrt(mu[c])
        mu[c] = cost[c] + (w_unsafe + k_unsafe * (safe_d - m) if m < safe_d else 0.0)  # the total
    if guarded:  # + k_mate · the largest mate shortfall (`mate_shortfall`), after the penalty
        for c in range(N_EXTRA):
            t_m = _min(turn[c], m_h)
            worst = 0.0
            for s in range(n_mates):
                row = mates[s]
                if c == 0:
                    pu = _dot(row[6], row[7], row[8], up0, up1, up2)
                    wu = _dot(row[9], row[10], row[11], up0, up1, up2)
                    bu = _dot(row[12], row[13], row[14], up0, up1, up2)
                else:
                    pu = v0 * _dot(row[6], row[7], row[8], c0, c1, c2)
                    wu = v0 * _dot(row[9], row[10], row[11], c0, c1, c2)
                    bu = v0 * _dot(row[12], row[13], row[14], c0, c1, c2)
                m2 = _miss2(row[0], row[1], row[2], row[3], row[4], row[5], pu, wu, bu, uu, t_m, m_h)
                worst = _max(worst, _max(row[15] - math.sqrt(m2), 0.0))
            mu[c] = mu[c] + k_mate * worst

    # the grid, by bands of its cost without the penalty (`cost`, the base): the chosen candidate is
    # the first minimum of the totals base + penalty (+ k_mate · mate shortfall) in candidate order
    # (the reference's argmin), and where the penalty is ≥ 0 (w_unsafe, k_unsafe ≥ 0; safe_d − μ > 0
    # where it applies, and base + penalty rounds to ≥ base), the mate term too (k_mate finite ≥ 0,
    # the shortfall ≥ 0) and every base finite (so no total is NaN: the penalty of a finite or NaN μ
    # is finite or 0; a mate shortfall is NaN only from a mate's NaN velocity, and then for every
    # candidate, whose totals are all NaN: the bands keep candidate 0, the reference's first NaN), a
    # candidate whose base exceeds the best total found cannot be chosen. So the grid's misses are
    # computed band by band, cheapest bases first, until the best total is below every base left:
    # usually a swerve a few steps from ĝ is safe, and the bands beyond are never computed.
    # Otherwise (a NaN or infinite base, negative weights) all at once.
    n_g = len(a_c)
    idx = work[2]
    lazy = w_unsafe >= 0.0 and k_unsafe >= 0.0
    for c in range(n_c):
        if cost[c] - cost[c] != 0.0:  # NaN or ±inf
            lazy = False
    best = 0
    best_total = mu[0]
    if mu[1] < best_total:
        best = 1
        best_total = mu[1]
    done = -np.inf  # the grid's candidates with base ≤ done are computed
    step = BAND
    while True:
        lo = np.inf
        if lazy:
            for e in range(n_g):
                x = cost[N_EXTRA + e]
                if x > done and x < lo:
                    lo = x
            if not lo < np.inf or best_total < lo:
                break
            hi = lo + step
            step = 4.0 * step
        else:
            hi = np.inf
        n_b = 0
        for e in range(n_g):
            x = cost[N_EXTRA + e]
            if not lazy or (x > done and x <= hi):
                idx[n_b] = e
                n_b += 1
        _band_misses(
            scratch,
            used,
            idx,
            n_b,
            a_c,
            b_c,
            g_c,
            (vi_h, vi_l, vi2, den, moving, fw, speed2, omega, a_max),
            cands,
            h0,
            h1,
            h2,
            q0,
            q1,
            q2,
            v0,
            uu,
            horizon,
            has_age,
        )
        if guarded:
            _band_mates(mates, n_mates, n_b, cands, h0, h1, h2, q0, q1, q2, v0, uu, m_h)
        band_mu = cands[8]
        band_mate = cands[9]
        for t in range(n_b):
            e = idx[t]
            m = band_mu[t]
            x = cost[N_EXTRA + e] + (w_unsafe + k_unsafe * (safe_d - m) if m < safe_d else 0.0)
            if guarded:
                x = x + k_mate * band_mate[t]
            if lazy:
                # the first minimum: bands are in candidate order, but a later band may hold a
                # tie of lower index (its base is higher, its penalty lower)
                if x < best_total or (x == best_total and N_EXTRA + e < best):
                    best = N_EXTRA + e
                    best_total = x
            else:
                cost[N_EXTRA + e] = x
        if not lazy:
            break
        done = hi
    if not lazy:  # the reference's scan: the first minimum, or the first NaN
        cost[0] = mu[0]
        cost[1] = mu[1]
        best = 0
        best_cost = 0.0
        for c in range(n_c):
            x = cost[c]
            if c == 0:
                best_cost = x
                if x != x:
                    break
            elif x < best_cost or x != x:
                best = c
                best_cost = x
                if x != x:
                    break
    if best == 0:
        return g[0], g[1], g[2], threats
    if best == 1:
        return c0, c1, c2, threats
    e = best - N_EXTRA
    ac, bc, gc = a_c[e], b_c[e], g_c[e]
    return (
        ac * h0 + bc * q0 + gc * 0.0,
        ac * h1 + bc * q1 + gc * 0.0,
        ac * h2 + bc * q2 + gc * 1.0,
        threats,
    )


# -- the paper rule (zenswarm.avoidance.paper) ---------------------------------------------------


@inline
def _cpa_direction(rel0, rel1, rel2, i0, i1, i2, j0, j1, j2, m0, m1, m2, si, sj, sc, ic):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.paper.cpa_direction for one pair."""
    h0, h1, h2 = _cross(i0, i1, i2, j0, j1, j2)
    hn = _norm(h0, h1, h2)
    side = -1.0 if _dot(h0, h1, h2, rel0, rel1, rel2) >= 0.0 else 1.0
    hd = hn if hn > 0 else 1.0
    x0, x1, x2 = side * (h0 / hd), side * (h1 / hd), side * (h2 / hd)
    if ic[I_H_ONLY]:
        return x0, x1, x2
    vi_n = _norm(i0, i1, i2)
    speeds = vi_n * _norm(j0, j1, j2)
    sin_a = hn / speeds if speeds > 0 else 0.0
    if sin_a >= sc[S_SIN_MIN]:
        return x0, x1, x2
    r0, r1, r2 = _starboard_of(i0, i1, i2, vi_n)
    if _dot(i0, i1, i2, j0, j1, j2) < 0.0:  # head-on
        return r0, r1, r2
    u0, u1, u2 = _unit(i0, i1, i2, vi_n)
    mu = _dot(m0, m1, m2, u0, u1, u2)
    p0, p1, p2 = m0 - mu * u0, m1 - mu * u1, m2 - mu * u2
    pn = _norm(p0, p1, p2)
    if pn > sc[S_OVERTAKE]:
        p0, p1, p2 = _unit(p0, p1, p2, pn)
        return -p0, -p1, -p2
    t = 1.0 if si < sj else -1.0
    return t * r0, t * r1, t * r2


@inline
def _paper_pair(p0, p1, p2, v_0, v_1, v_2, vv, latched, sc):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.paper.PaperRule.decide's threat test of one pair (rel p, relative velocity
    v, vv = v·v): (threat, miss vector m)."""
    moving = vv >= 1e-12
    if moving:
        tau = -_dot(p0, p1, p2, v_0, v_1, v_2) / vv
        t = tau
    else:
        tau = np.inf
        t = 0.0
    m0, m1, m2 = p0 + v_0 * t, p1 + v_1 * t, p2 + v_2 * t
    thr = sc[S_D0] + (sc[S_OFF] if latched else sc[S_ON])
    threat = moving and tau > 0.0 and tau <= sc[S_TAU_H] and _norm(m0, m1, m2) < thr
    return threat, m0, m1, m2


@inline
def _paper_term(p0, p1, p2, i0, i1, i2, j0, j1, j2, m0, m1, m2, si, sj, rk, kci, sc, ic):  # type: ignore[no-untyped-def]
    """zenswarm.avoidance.paper.PaperRule.decide's f_cpa term of one threat pair."""
    e0, e1, e2 = _cpa_direction(p0, p1, p2, i0, i1, i2, j0, j1, j2, m0, m1, m2, si, sj, sc, ic)
    mag = kci * _psi(rk, sc[S_D_SAFE2], sc[S_INV_SQRT_DSAFE2], sc[S_R_MIN])
    if ic[I_EQ32]:
        h0, h1, h2 = _cross(i0, i1, i2, j0, j1, j2)
        hn = _norm(h0, h1, h2)
        sin_a = hn / _max(_norm(i0, i1, i2) * _norm(j0, j1, j2), EPS)
        d_line = abs(_dot(h0, h1, h2, p0, p1, p2)) / _max(hn, EPS)
        mag = mag * sin_a * d_line / _max(rk, sc[S_R_MIN])
    return mag * e0, mag * e1, mag * e2


# -- decide (zenswarm.model) -------------------------------------------------------------------


@jit
def decide_buffers(start, focal, sc, a_c):  # type: ignore[no-untyped-def]
    """The reused buffers of `decide_into` for the focal UAVs' pairs (pair rows `start`): the vo
    rule's work (`_vo`) and one focal's pairs (rel and relative velocity (·, 6), r, the other-swarm
    flags)."""
    most = 0  # the most pairs of one focal UAV: the size of the per-pair buffers
    for s in range(len(focal)):
        i = focal[s]
        most = max(most, start[i + 1] - start[i])
    rows = most * (most + 1) if sc[S_HULL] > 0.0 else most  # with a hull: (1 + mates) rows per pair
    n_c = N_EXTRA + len(a_c)
    mates = most if sc[S_K_MATE] > 0.0 else 0  # the mate guard's rows (step 8)
    work = (np.empty((10, n_c)), np.empty((rows, 16)), np.empty(n_c, dtype=np.int64), np.empty((mates, 16)))
    return work, np.empty((most, 6)), np.empty(most), np.zeros(most, dtype=np.bool_)


@jit
def decide_pairs(  # type: ignore[no-untyped-def]
    pos,
    vel,
    swarm,
    goal,
    fixed_wing,
    age,
    focal,
    pair_i,
    pair_j,
    latched,
    w,
    kk,
    kc,
    sc,
    ic,
    a_c,
    b_c,
    g_c,
    const,
):
    """zenswarm.model.decide: new velocities (M, 3), latches (P,), threats (M,)."""
    m = len(focal)
    start = _row_starts(pair_i, len(pos))
    out_vel = np.empty((m, 3))
    out_latched = np.zeros(len(pair_i), dtype=np.bool_)
    threats = np.zeros(m, dtype=np.int64)
    buffers = decide_buffers(start, focal, sc, a_c)
    decide_into(
        pos,
        vel,
        swarm,
        goal,
        fixed_wing,
        age,
        focal,
        start,
        pair_j,
        latched,
        w,
        kk,
        kc,
        sc,
        ic,
        a_c,
        b_c,
        g_c,
        const,
        buffers,
        out_vel,
        out_latched,
        threats,
    )
    return out_vel, out_latched, threats


@jit
def decide_into(  # type: ignore[no-untyped-def]
    pos,
    vel,
    swarm,
    goal,
    fixed_wing,
    age,
    focal,
    start,
    pair_j,
    latched,
    w,
    kk,
    kc,
    sc,
    ic,
    a_c,
    b_c,
    g_c,
    const,
    buffers,
    out_vel,
    out_latched,
    threats,
):
    """`decide_pairs` into given arrays: new velocities out_vel (M, 3), the latches of the focal
    UAVs' pairs into out_latched (P,) (others untouched), threats (M,); UAV i's pairs are
    start[i]..start[i + 1] (`_row_starts`), `buffers` from `decide_buffers`.

    One pass over a focal UAV's pairs computes each pair's terms and adds them to every sum it
    enters (flocking, the paper rule's f_cpa, repulsion): each sum still adds its terms in pair
    order, so the result is the same double as the reference's pass per sum. The vo rule, which
    needs all the focal's pairs at once, gets them in the per-focal buffers."""
    m = len(focal)
    d_safe1 = sc[S_D_SAFE1]
    d_safe2 = sc[S_D_SAFE2]
    d_sep = sc[S_D_SEP]
    d0 = sc[S_D0]
    r_min = sc[S_R_MIN]
    inv_sqrt_dsep = sc[S_INV_SQRT_DSEP]
    friction = ic[I_FRICTION] != 0
    v_tor, r0_tor, k_tor, c_tor = sc[S_V_TOR], sc[S_R0_TOR], sc[S_K_TOR], sc[S_C_TOR]
    # below this |v_j - v_i|² the relative speed is surely under v_tor ≤ v_allowed: the friction
    # gain is 0 and the terms x · 0 of a finite x are zeros that leave the sums as they are (they
    # start at +0.0); a NaN velocity takes the full path, whose NaN the reference spreads too
    slow2 = (v_tor * (1.0 - 1e-9)) * (v_tor * (1.0 - 1e-9))
    knee, offset, two_a = sc[S_BRAKE_KNEE], sc[S_BRAKE_OFFSET], sc[S_BRAKE_2A]
    use_net = ic[I_NET] != 0
    is_vo = ic[I_RULE] == 1
    work, ldiff, lr, lother = buffers
    g = np.empty(3)
    for s in range(m):
        i = focal[s]
        a = start[i]
        b = start[i + 1]
        si = swarm[i]
        o0, o1, o2 = vel[i, 0], vel[i, 1], vel[i, 2]
        q0, q1, q2 = pos[i, 0], pos[i, 1], pos[i, 2]
        t0, t1, t2 = goal[i, 0] - q0, goal[i, 1] - q1, goal[i, 2] - q2
        tn = _norm(t0, t1, t2)
        gd0, gd1, gd2 = _unit(t0, t1, t2, tn)
        kki = kk[i]
        kci = kc[i]
        # the sums over S_i (alignment a_ij, cohesion p_ij), of the paper rule (f_cpa), of the
        # repulsion over R_i and the safety net; their counts
        fa0 = fa1 = fa2 = fc0 = fc1 = fc2 = 0.0
        cp0 = cp1 = cp2 = 0.0
        fs0 = fs1 = fs2 = 0.0
        n_s = 0
        n_thr = 0
        n_r = 0
        for k in range(a, b):
            j = pair_j[k]
            x0, x1, x2 = vel[j, 0] - o0, vel[j, 1] - o1, vel[j, 2] - o2
            p0, p1, p2 = pos[j, 0] - q0, pos[j, 1] - q1, pos[j, 2] - q2
            vvk = x0 * x0 + x1 * x1 + x2 * x2
            rk = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
            out_latched[k] = False
            same = swarm[j] == si
            if is_vo:  # _vo reads all the focal's pairs (the hull: its mates too)
                t = k - a
                ldiff[t, 0], ldiff[t, 1], ldiff[t, 2] = x0, x1, x2
                ldiff[t, 3], ldiff[t, 4], ldiff[t, 5] = p0, p1, p2
                lr[t] = rk
                lother[t] = not same and rk < d_safe2
            rep = False
            if same:
                if not rk < d_safe1:
                    continue
                if friction:
                    if not vvk < slow2:
                        speed_rel = math.sqrt(vvk)
                        v_allowed = _max(v_tor, _braking_curve(rk - r0_tor, k_tor, knee, offset, two_a))
                        excess = speed_rel - v_allowed
                        gain = c_tor * excess / (speed_rel if speed_rel > 0 else 1.0) if excess > 0.0 else 0.0
                        fa0 += x0 * gain
                        fa1 += x1 * gain
                        fa2 += x2 * gain
                else:
                    fa0 += x0
                    fa1 += x1
                    fa2 += x2
                fc0 += p0
                fc1 += p1
                fc2 += p2
                n_s += 1
                rep = rk < d_sep
            else:
                oth = rk < d_safe2
                if is_vo:
                    rep = use_net and oth and rk < d0
                elif oth:
                    threat, m0, m1, m2 = _paper_pair(p0, p1, p2, x0, x1, x2, vvk, latched[k], sc)
                    if threat:
                        out_latched[k] = True
                        e0, e1, e2 = _paper_term(
                            p0,
                            p1,
                            p2,
                            o0,
                            o1,
                            o2,
                            vel[j, 0],
                            vel[j, 1],
                            vel[j, 2],
                            m0,
                            m1,
                            m2,
                            si,
                            swarm[j],
                            rk,
                            kci,
                            sc,
                            ic,
                        )
                        cp0 += e0
                        cp1 += e1
                        cp2 += e2
                        n_thr += 1
                    else:
                        rep = use_net and rk < d0
            if rep:
                dd = _max(rk, r_min)
                mag = kki * _psi(rk, d_sep, inv_sqrt_dsep, r_min)
                fs0 += mag * (-p0 / dd)
                fs1 += mag * (-p1 / dd)
                fs2 += mag * (-p2 / dd)
                n_r += 1
        ds = float(max(n_s, 1))
        fa0, fa1, fa2, fc0, fc1, fc2 = fa0 / ds, fa1 / ds, fa2 / ds, fc0 / ds, fc1 / ds, fc2 / ds
        # the avoidance rule
        if is_vo:
            if ic[I_AIM_SWARM]:  # aim_direction: the mean offset of S_i is the cohesion sum
                kf = float(n_s)
                f = kf / (kf + 1.0)
                y0, y1, y2 = t0 - fc0 * f, t1 - fc1 * f, t2 - fc2 * f
                g[0], g[1], g[2] = _unit(y0, y1, y2, _norm(y0, y1, y2))
            else:
                g[0], g[1], g[2] = gd0, gd1, gd2
            d0_, d1_, d2_, n_thr = _vo(
                a,
                b,
                i,
                vel,
                fixed_wing,
                age,
                pair_j,
                lother,
                ldiff,
                latched,
                out_latched,
                g,
                sc,
                ic,
                a_c,
                b_c,
                g_c,
                const,
                work,
                swarm,
                lr,
            )
            if ic[I_UNIT_TARGET]:
                ft0, ft1, ft2 = d0_, d1_, d2_
            else:
                ft0, ft1, ft2 = d0_ * tn, d1_ * tn, d2_ * tn
        else:
            dc = float(max(n_thr, 1))
            cp0, cp1, cp2 = cp0 / dc, cp1 / dc, cp2 / dc
            if ic[I_UNIT_TARGET]:
                ft0, ft1, ft2 = gd0, gd1, gd2
            else:
                ft0, ft1, ft2 = t0, t1, t2
        threats[s] = n_thr
        dr = float(max(n_r, 1))
        fs0, fs1, fs2 = fs0 / dr, fs1 / dr, fs2 / dr
        # _combine
        w1, w2, w3, w4 = w[0, i], w[1, i], w[2, i], w[3, i]
        r0, r1, r2 = fs0 + cp0, fs1 + cp1, fs2 + cp2
        v0_ = w1 * r0 + w2 * fa0 + w3 * fc0 + w4 * ft0
        v1_ = w1 * r1 + w2 * fa1 + w3 * fc1 + w4 * ft1
        v2_ = w1 * r2 + w2 * fa2 + w3 * fc2 + w4 * ft2
        if ic[I_EXCLUSIVE] and n_thr > 0:
            if ic[I_KEEPS_VELOCITY]:
                v0_, v1_, v2_ = o0 + w1 * r0, o1 + w1 * r1, o2 + w1 * r2
            else:
                v0_, v1_, v2_ = w1 * r0 + w4 * ft0, w1 * r1 + w4 * ft1, w1 * r2 + w4 * ft2
        out_vel[s, 0], out_vel[s, 1], out_vel[s, 2] = _constrain(fixed_wing[i], o0, o1, o2, v0_, v1_, v2_, sc)


# -- candidate pairs and the engine's steps (zenswarm.engine) ------------------------------------


@jit
def dense_pairs(n):  # type: ignore[no-untyped-def]
    """zenswarm.model.dense_pairs of all n UAVs: every (i, j), j ≠ i, sorted by (i, j)."""
    pi = np.empty(n * (n - 1), dtype=np.int64)
    pj = np.empty(n * (n - 1), dtype=np.int64)
    k = 0
    for i in range(n):
        for j in range(n):
            if j != i:
                pi[k] = i
                pj[k] = j
                k += 1
    return pi, pj


@jit
def cell_pairs(pos, reach):  # type: ignore[no-untyped-def]
    """Ordered pairs (i, j), sorted by (i, j), of every pair with |p_j − p_i|² ≤ `reach`² (`reach`
    a little over the interaction range, so a superset of the pairs `decide` uses, which filters
    them): a cell list of cubes of side `reach`, so the cost grows with the neighbours, not N²."""
    n = len(pos)
    if n == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    lo = np.empty(3)
    dims = np.empty(3, dtype=np.int64)
    for c in range(3):
        lo[c] = pos[0, c]
        hi = pos[0, c]
        for i in range(n):
            lo[c] = min(lo[c], pos[i, c])
            hi = max(hi, pos[i, c])
        dims[c] = int((hi - lo[c]) / reach) + 1
    cell = np.empty((n, 3), dtype=np.int64)
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        for c in range(3):
            cell[i, c] = min(int((pos[i, c] - lo[c]) / reach), dims[c] - 1)
        key[i] = (cell[i, 0] * dims[1] + cell[i, 1]) * dims[2] + cell[i, 2]
    n_cells = dims[0] * dims[1] * dims[2]
    table = n_cells <= 8 * n + 4096  # a table of cell starts (counting sort), else binary search
    if table:
        start_of = np.zeros(n_cells + 1, dtype=np.int64)
        for i in range(n):
            start_of[key[i] + 1] += 1
        for c in range(n_cells):
            start_of[c + 1] += start_of[c]
        fill = start_of[:-1].copy()
        order = np.empty(n, dtype=np.int64)
        for i in range(n):
            order[fill[key[i]]] = i
            fill[key[i]] += 1
    else:
        start_of = np.zeros(1, dtype=np.int64)
        order = np.argsort(key, kind="mergesort")
    sorted_keys = key[order]
    spos = np.empty((n, 3))  # positions in cell order: the candidates of a cell are contiguous
    for t in range(n):
        for c in range(3):
            spos[t, c] = pos[order[t], c]
    reach2 = reach * reach
    counts = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):  # first pass: how many neighbours each UAV has
        counts[i + 1] = counts[i] + _near(
            i, pos, cell, dims, table, start_of, sorted_keys, order, spos, reach2, counts, 0, False
        )
    pi = np.empty(counts[n], dtype=np.int64)
    pj = np.empty(counts[n], dtype=np.int64)
    for i in range(n):  # second pass: write them, sorted
        _near(i, pos, cell, dims, table, start_of, sorted_keys, order, spos, reach2, pj, counts[i], True)
        a = counts[i]
        b = counts[i + 1]
        pi[a:b] = i
        for u in range(a + 1, b):  # insertion sort of i's neighbours (a short run)
            v = pj[u]
            t = u - 1
            while t >= a and pj[t] > v:
                pj[t + 1] = pj[t]
                t -= 1
            pj[t + 1] = v
    return pi, pj


@inline
def _near(i, pos, cell, dims, table, start_of, sorted_keys, order, spos, reach2, out, at, write):  # type: ignore[no-untyped-def]
    """`cell_pairs`' scan of UAV i's 27 cells: the number of neighbours j ≠ i within reach; with
    `write`, the neighbours are also written to out[at], out[at + 1], …"""
    k = 0
    p0, p1, p2 = pos[i, 0], pos[i, 1], pos[i, 2]
    z_lo = max(cell[i, 2] - 1, 0)
    z_hi = min(cell[i, 2] + 1, dims[2] - 1)
    for dx in range(-1, 2):
        x = cell[i, 0] + dx
        if x < 0 or x >= dims[0]:
            continue
        for dy in range(-1, 2):
            y = cell[i, 1] + dy
            if y < 0 or y >= dims[1]:
                continue
            # the cells (x, y, z − 1 … z + 1) have consecutive keys: one range
            base = (x * dims[1] + y) * dims[2]
            if table:
                a = start_of[base + z_lo]
                b = start_of[base + z_hi + 1]
            else:
                a = _search(sorted_keys, base + z_lo, False)
                b = _search(sorted_keys, base + z_hi, True)
            for t in range(a, b):
                d0 = spos[t, 0] - p0
                d1 = spos[t, 1] - p1
                d2 = spos[t, 2] - p2
                if d0 * d0 + d1 * d1 + d2 * d2 <= reach2:
                    j = order[t]
                    if j == i:
                        continue
                    if write:
                        out[at + k] = j
                    k += 1
    return k


@jit
def latched_of(keys, latch_keys):  # type: ignore[no-untyped-def]
    """zenswarm.engine.Engine._latched_of: whether each sorted pair key is among the sorted latch keys."""
    out = np.zeros(len(keys), dtype=np.bool_)
    t = 0
    for k in range(len(keys)):
        while t < len(latch_keys) and latch_keys[t] < keys[k]:
            t += 1
        if t < len(latch_keys) and latch_keys[t] == keys[k]:
            out[k] = True
    return out


@inline
def _fly(pos, vel, new_vel, dt, out_pos, out_vel, step):  # type: ignore[no-untyped-def]
    """The engine's update v = v_new, p = p + v_new·dt of every row, the state written to out_*[step]."""
    for i in range(len(pos)):
        for c in range(3):
            vel[i, c] = new_vel[i, c]
            pos[i, c] = pos[i, c] + new_vel[i, c] * dt
            out_pos[step, i, c] = pos[i, c]
            out_vel[step, i, c] = vel[i, c]


@jit
def run_steps(  # type: ignore[no-untyped-def]
    pos,
    vel,
    swarm,
    goal,
    fixed_wing,
    latch_keys,
    dense,
    reach,
    w,
    kk,
    kc,
    sc,
    ic,
    a_c,
    b_c,
    g_c,
    const,
    out_pos,
    out_vel,
):
    """`len(out_pos)` engine steps of the UAVs (pos, vel: (n, 3), updated in place) under perfect
    links: candidate pairs, `decide`, p += v·dt, as `zenswarm.engine.Engine.step`; writes each
    step's state into out_pos/out_vel (K, n, 3). `latch_keys` are sorted keys i·n + j of latched
    pairs; returns the keys after the last step."""
    n = len(pos)
    dt = sc[S_DT]
    age = np.zeros(n)
    focal = np.arange(n)
    new_vel = np.empty((n, 3))
    threats = np.zeros(n, dtype=np.int64)
    if dense:  # the pairs, their keys, row starts and buffers once for all the steps
        pi, pj = dense_pairs(n)
        keys = pi * n + pj
        start = _row_starts(pi, n)
        buffers = decide_buffers(start, focal, sc, a_c)
        out_latched = np.empty(len(pi), dtype=np.bool_)
    for step in range(len(out_pos)):
        if not dense:
            pi, pj = cell_pairs(pos, reach)
            keys = pi * n + pj
            start = _row_starts(pi, n)
            buffers = decide_buffers(start, focal, sc, a_c)
            out_latched = np.empty(len(pi), dtype=np.bool_)
        latched = latched_of(keys, latch_keys)
        decide_into(
            pos,
            vel,
            swarm,
            goal,
            fixed_wing,
            age,
            focal,
            start,
            pj,
            latched,
            w,
            kk,
            kc,
            sc,
            ic,
            a_c,
            b_c,
            g_c,
            const,
            buffers,
            new_vel,
            out_latched,
            threats,
        )
        latch_keys = keys[out_latched]
        _fly(pos, vel, new_vel, dt, out_pos, out_vel, step)
    return latch_keys


@inline
def _near_pairs(pos, pair_i, pair_j, limit2, sel):  # type: ignore[no-untyped-def]
    """The candidate pairs within sqrt(`limit2`) [m] of each other now, in their order: their
    indices into pair_i/pair_j written to sel[:count]; returns count."""
    count = 0
    for k in range(len(pair_i)):
        i = pair_i[k]
        j = pair_j[k]
        d0 = pos[j, 0] - pos[i, 0]
        d1 = pos[j, 1] - pos[i, 1]
        d2 = pos[j, 2] - pos[i, 2]
        if d0 * d0 + d1 * d1 + d2 * d2 <= limit2:
            sel[count] = k
            count += 1
    return count


@inline
def _moved(pos, built, move2):  # type: ignore[no-untyped-def]
    """Whether some row of pos is more than sqrt(`move2`) [m] from its row in `built`."""
    for r in range(len(pos)):
        e0 = pos[r, 0] - built[r, 0]
        e1 = pos[r, 1] - built[r, 1]
        e2 = pos[r, 2] - built[r, 2]
        if e0 * e0 + e1 * e1 + e2 * e2 > move2:
            return True
    return False


@jit
def run_stack_steps(  # type: ignore[no-untyped-def]
    pos,
    vel,
    swarm,
    goal,
    fixed_wing,
    pair_i,
    pair_j,
    latched,
    reach,
    skin,
    w,
    kk,
    kc,
    sc,
    ic,
    a_c,
    b_c,
    g_c,
    const,
    out_pos,
    out_vel,
):
    """`len(out_pos)` steps of a stacked fleet (`zenswarm.optimize.batch`) under perfect links on a
    fixed candidate pair list (pair_i, pair_j: sorted by (i, j)) with per-row gains w (4, n), kk and
    kc (n,): `decide`, p += v·dt, as `run_steps`. pos, vel (n, 3) [m, m/s] are updated in place and
    each step's state written to out_pos/out_vel (K, n, 3); `latched` (P,) holds each pair's latch
    before the first step; returns the latches after the last step.

    With `reach` > 0 [m] (at least the interaction range: no pair farther apart gets a term or a
    latch from `decide`), `decide` gets a Verlet list instead of every candidate pair: the pairs
    within reach + `skin` [m] when the list was built, in their order, rebuilt as soon as some UAV
    has moved more than skin / 2 since. Every pair within reach is on it (two UAVs close in by at
    most skin), so each step is bit-equal to deciding on all the pairs. A pair left off a list is
    beyond reach at each of its decisions, where `decide` would unlatch it: its latch is cleared
    when the list is built. The row starts and the buffers of `decide_into` are made per list
    (the buffers once, for all the pairs)."""
    n = len(pos)
    dt = sc[S_DT]
    age = np.zeros(n)
    focal = np.arange(n)
    new_vel = np.empty((n, 3))
    threats = np.zeros(n, dtype=np.int64)
    every = reach <= 0.0
    start = _row_starts(pair_i, n)
    buffers = decide_buffers(start, focal, sc, a_c)
    limit2 = (reach + skin) * (reach + skin)
    move2 = 0.25 * skin * skin
    master = latched.copy()  # every candidate pair's latch while the pairs off the list stay unlatched
    sel = np.arange(len(pair_i))
    count = len(pair_i)
    built = pos.copy()
    sub_j = pair_j
    cur = latched.copy()
    nxt = np.empty_like(cur)
    fresh = not every
    for step in range(len(out_pos)):
        if fresh:  # (re)build the list at the current positions
            for t in range(count):  # the latches of the list that ends
                master[sel[t]] = cur[t]
            count = _near_pairs(pos, pair_i, pair_j, limit2, sel)
            sub_j = pair_j[sel[:count]]
            start = _row_starts(pair_i[sel[:count]], n)
            cur = master[sel[:count]]
            nxt = np.empty_like(cur)
            master[:] = False
            built[:, :] = pos
            fresh = False
        decide_into(
            pos,
            vel,
            swarm,
            goal,
            fixed_wing,
            age,
            focal,
            start,
            sub_j,
            cur,
            w,
            kk,
            kc,
            sc,
            ic,
            a_c,
            b_c,
            g_c,
            const,
            buffers,
            new_vel,
            nxt,
            threats,
        )
        cur, nxt = nxt, cur
        _fly(pos, vel, new_vel, dt, out_pos, out_vel, step)
        fresh = not every and _moved(pos, built, move2)
    if every:
        return cur
    for t in range(count):
        master[sel[t]] = cur[t]
    return master


# -- the optimiser's batched scoring (zenswarm.optimize.batched_scoring) -------------------------


@inline
def _pairwise_block(a, lo, n):  # type: ignore[no-untyped-def]
    """a[lo:lo + n], n ≤ 128, summed as numpy does: fewer than 8 in turn, else 8 strided accumulators."""
    if n < 8:
        res = 0.0
        for f in range(lo, lo + n):
            res += a[f]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        b = lo + i
        r0, r1, r2, r3 = r0 + a[b], r1 + a[b + 1], r2 + a[b + 2], r3 + a[b + 3]
        r4, r5, r6, r7 = r4 + a[b + 4], r5 + a[b + 5], r6 + a[b + 6], r7 + a[b + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for f in range(lo + i, lo + n):
        res += a[f]
    return res


@jit
def _pairwise_sum(a, lo, n):  # type: ignore[no-untyped-def]
    """a[lo:lo + n] summed in the order of numpy's pairwise summation (analysis.fitness.pairwise_sum):
    halved at a multiple of 8 above 128 entries, the halves' sums added; without recursion (numba
    cannot cache a recursive function), by a post-order walk of the halves."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    seg = np.empty((64, 3), dtype=np.int64)  # (lo, n, state): 0 new, 1 left done, 2 both done
    vals = np.empty(64)
    top = 1
    seg[0, 0], seg[0, 1], seg[0, 2] = lo, n, 0
    nv = 0
    while top > 0:
        s_lo, s_n, state = seg[top - 1, 0], seg[top - 1, 1], seg[top - 1, 2]
        if s_n <= 128:
            vals[nv] = _pairwise_block(a, s_lo, s_n)
            nv += 1
            top -= 1
            continue
        half = s_n // 2
        half -= half % 8
        if state == 2:
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            top -= 1
            continue
        seg[top - 1, 2] = state + 1
        if state == 0:
            seg[top, 0], seg[top, 1], seg[top, 2] = s_lo, half, 0
        else:
            seg[top, 0], seg[top, 1], seg[top, 2] = s_lo + half, s_n - half, 0
        top += 1
    return vals[0]


@jit
def score_pairs(pos, vel, speed, act, codes, d_col, d0, dist, risk, cos_sum, cnt_i, min_i, cnt_s, min_s):  # type: ignore[no-untyped-def]
    """The pair pass of `batched_scoring._score_group` over samples t of pos, vel (m, N, 3) [m, m/s],
    speed (m, N) [m/s] of the active velocities, act (m, N), codes (N,) swarm codes: per unordered
    pair p (i < j, triu order) dist[p, t] = √((dx² + dy²) + dz²); per sample risk = 2·#{d < d_col} +
    #{d = d_col} over active pairs, cos_sum = Σ of the same-swarm cosines over the (N, N) matrix in
    numpy's pairwise order, and per inter-/same-swarm pairs cnt = #{d < d0}, min = min d (inf: none)."""
    m, n = pos.shape[0], pos.shape[1]
    u = np.empty((n, 3))
    flat = np.zeros(n * n)
    for t in range(m):
        for i in range(n):
            sp = speed[t, i]
            f = sp if sp > 1e-9 else 1e-9
            for c in range(3):
                u[i, c] = vel[t, i, c] / f if sp > 1e-9 else 0.0
        lt = 0
        eq = 0
        ci = 0
        cs = 0
        mi = np.inf
        ms = np.inf
        p = 0
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[t, j, 0] - pos[t, i, 0]
                dy = pos[t, j, 1] - pos[t, i, 1]
                dz = pos[t, j, 2] - pos[t, i, 2]
                d2 = dx * dx
                d2 = d2 + dy * dy
                d2 = d2 + dz * dz
                d = math.sqrt(d2)
                dist[p, t] = d
                p += 1
                if act[t, i] and act[t, j]:
                    if d < d_col:
                        lt += 1
                    elif d == d_col:
                        eq += 1
                if codes[i] == codes[j]:
                    if d < d0:
                        cs += 1
                    if d < ms:
                        ms = d
                    c = u[j, 0] * u[i, 0] + 0.0
                    c = c + u[j, 1] * u[i, 1]
                    c = c + u[j, 2] * u[i, 2]
                    flat[i * n + j] = c
                    flat[j * n + i] = c
                else:
                    if d < d0:
                        ci += 1
                    if d < mi:
                        mi = d
        risk[t] = 2 * lt + eq
        cnt_i[t] = ci
        cnt_s[t] = cs
        min_i[t] = mi
        min_s[t] = ms
        cos_sum[t] = _pairwise_sum(flat, 0, n * n)
