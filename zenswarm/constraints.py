"""The flight constraints of docs/spec/model.md §1.4 (eq 2-4 and the pitch band), per UAV type.

Velocities in m/s, frame as in `zenswarm.model`; internal helpers take component-major (3, M)
arrays. On the default path (`tau_c = 0`) only IEEE-exact operations run, so both runtimes agree
bit for bit; with a command lag the turn uses arccos/cos/sin.
"""

from __future__ import annotations

import math

import numpy as np

from zenswarm.params import Params
from zenswarm.vectors import EPS, F64, Bool, dot, norm, starboard_of, unit


def constrain(v_old: F64, v_des: F64, fixed_wing: Bool, p: Params) -> F64:
    """Apply the flight constraints (eq 2-4, pitch) of each UAV's type to the step v_old → v_des.

    `v_old`, `v_des`: (M, 3) m/s; returns the new (M, 3) velocities [m/s].
    """
    out = constrain_cols(
        np.asarray(v_old, dtype=np.float64).T, np.asarray(v_des, dtype=np.float64).T, fixed_wing, p
    )
    return np.ascontiguousarray(out.T)


def constrain_cols(v_old: F64, v_des: F64, fixed_wing: Bool, p: Params) -> F64:
    """`constrain` on component-major (3, M) arrays."""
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
    c = np.minimum(np.maximum(dot(u_old, u_des), -1.0), 1.0)  # clip to [−1, 1]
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
    normal_n = norm(normal)
    reversal = normal_n <= EPS
    normal = unit(normal, normal_n)
    if np.count_nonzero(reversal):
        normal = np.where(reversal, starboard_of(u_old), normal)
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
    h = unit(np.stack([u[0], u[1], zeros]))
    h = np.where(norm(h) == 0, unit(np.stack([u_old[0], u_old[1], zeros])), h)
    h = np.where(norm(h) == 0, np.array([[1.0], [0.0], [0.0]]), h)
    cos_g = np.where(too_high, math.cos(p.pitch_max), math.cos(p.pitch_min))
    sin_g = np.where(too_high, math.sin(p.pitch_max), math.sin(p.pitch_min))
    clamped = np.stack([cos_g * h[0], cos_g * h[1], sin_g])
    return np.where(bad, clamped, u)


def _constrain_fixed_wing(v_old: F64, v_des: F64, kappa: float, p: Params) -> F64:
    """Constant cruise speed v0; turn- and pitch-limited (docs/spec/model.md §1.4)."""
    m = v_old.shape[1]
    both = np.concatenate((v_old, v_des), axis=1)  # one pass for the norms and units of both
    both_n = norm(both)
    u_both = unit(both, both_n)
    u_old = u_both[:, :m]
    u_des = np.where(both_n[m:] < EPS, u_old, u_both[:, m:])
    u = _turn_limited(u_old, u_des, kappa, p.theta_max)
    return p.v0 * _pitch_clamped(u, u_old, p)


def _constrain_quadrotor(v_old: F64, v_des: F64, kappa: float, p: Params) -> F64:
    """Variable speed up to v0, acceleration-, turn- and pitch-limited (docs/spec/model.md §1.4)."""
    speed_des = norm(v_des)
    vd = v_des * np.minimum(1.0, p.v0 / np.maximum(speed_des, EPS))
    delta = kappa * (vd - v_old)
    dn = norm(delta)
    cap = p.a_max * p.dt
    delta = delta * np.where(dn > cap, cap / np.where(dn > 0, dn, 1.0), 1.0)
    v = v_old + delta
    speed = norm(v)
    old_n = norm(v_old)
    moving = (old_n > EPS) & (speed > EPS)
    u_old = unit(v_old, old_n)
    u = _turn_limited(u_old, unit(v, speed), 1.0, p.theta_max)
    u = _pitch_clamped(u, u_old, p)
    return np.where(moving, speed * u, v)
