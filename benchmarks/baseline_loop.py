"""The benchmark's baseline: one model step (docs/spec/model.md §3.7) as a plain per-UAV Python loop.

For every active UAV it loops over every other active UAV (O(N²), no neighbour structure) and
evaluates the same forces as `zenswarm.model.decide`, CPA rule included, then the flight
constraints, with `math` on Python floats. It exists only to be timed against the vectorised
engine, and is checked once against it (agreement to ~1e-9). Units: m, m/s, s.
"""

from __future__ import annotations

import math

import numpy as np

from zenswarm.avoidance.paper import PaperParams
from zenswarm.engine import Engine
from zenswarm.params import Params

Vec = tuple[float, float, float]
_EPS = 1e-9


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(s: float, a: Vec) -> Vec:
    return (s * a[0], s * a[1], s * a[2])


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(a: Vec) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec) -> Vec:
    n = _norm(a)
    return (0.0, 0.0, 0.0) if n < _EPS else (a[0] / n, a[1] / n, a[2] / n)


def _starboard(v: Vec) -> Vec:
    side = (v[1], -v[0], 0.0)
    return (0.0, -1.0, 0.0) if _norm(side) < 1e-6 * _norm(v) else _unit(side)


def _psi(r: float, reach: float, r_min: float) -> float:
    return 1.0 / math.sqrt(max(r, r_min)) - 1.0 / math.sqrt(reach) if r <= reach else 0.0


def _braking(r: float, a: float, p: float) -> float:
    if r <= 0.0:
        return 0.0
    return r * p if r * p < a / p else math.sqrt(max(2.0 * a * r - a * a / (p * p), 0.0))


def _cpa_direction(rel: Vec, vi: Vec, vj: Vec, miss: Vec, si: int, sj: int, q: PaperParams) -> Vec:
    h = _cross(vi, vj)
    hn = _norm(h)
    h_hat = _scale(1.0 / hn, h) if hn > 0 else h
    crossing_dir = _scale(-1.0 if _dot(h, rel) >= 0.0 else 1.0, h_hat)
    if q.direction == "h_only":
        return crossing_dir
    speeds = _norm(vi) * _norm(vj)
    sin_a = hn / speeds if speeds > 0 else 0.0
    if sin_a >= q.sin_min:
        return crossing_dir
    right = _starboard(vi)
    if _dot(vi, vj) < 0.0:
        return right
    vi_hat = _unit(vi)
    m_perp = _sub(miss, _scale(_dot(miss, vi_hat), vi_hat))
    if _norm(m_perp) > q.overtake_miss_min:
        return _scale(-1.0, _unit(m_perp))
    return _scale(1.0 if si < sj else -1.0, right)


def _turn_limited(u_old: Vec, u_des: Vec, kappa: float, theta_max: float) -> Vec:
    c = min(max(_dot(u_old, u_des), -1.0), 1.0)
    alpha = math.acos(c)
    beta = min(kappa * alpha, theta_max)
    if not beta < alpha:
        return u_des
    normal = _sub(u_des, _scale(c, u_old))
    normal = _starboard(u_old) if _norm(normal) <= _EPS else _unit(normal)
    return _add(_scale(math.cos(beta), u_old), _scale(math.sin(beta), normal))


def _pitch_clamped(u: Vec, u_old: Vec, p: Params) -> Vec:
    if math.sin(p.pitch_min) <= u[2] <= math.sin(p.pitch_max):
        return u
    h = _unit((u[0], u[1], 0.0))
    if _norm(h) == 0:
        h = _unit((u_old[0], u_old[1], 0.0))
    if _norm(h) == 0:
        h = (1.0, 0.0, 0.0)
    g = p.pitch_max if u[2] > math.sin(p.pitch_max) else p.pitch_min
    return (math.cos(g) * h[0], math.cos(g) * h[1], math.sin(g))


def _constrain(v_old: Vec, v_des: Vec, fixed_wing: bool, p: Params) -> Vec:
    kappa = 1.0 if p.tau_c == 0 else min(1.0, p.dt / p.tau_c)
    u_old = _unit(v_old)
    if fixed_wing:
        u_des = u_old if _norm(v_des) < _EPS else _unit(v_des)
        return _scale(p.v0, _pitch_clamped(_turn_limited(u_old, u_des, kappa, p.theta_max), u_old, p))
    vd = _scale(min(1.0, p.v0 / max(_norm(v_des), _EPS)), v_des)
    delta = _scale(kappa, _sub(vd, v_old))
    dn = _norm(delta)
    cap = p.a_max * p.dt
    if dn > cap:
        delta = _scale(cap / dn, delta)
    v = _add(v_old, delta)
    speed = _norm(v)
    if not (_norm(v_old) > _EPS and speed > _EPS):
        return v
    u = _pitch_clamped(_turn_limited(u_old, _unit(v), 1.0, p.theta_max), u_old, p)
    return _scale(speed, u)


class LoopEngine:
    """The same step as `zenswarm.engine.Engine`, as nested Python loops over lists of floats."""

    def __init__(self, engine: Engine) -> None:
        """Start from the current state of `engine` (positions, velocities, latches, active set)."""
        f = engine.fleet
        n = len(engine.pos)
        self.params = engine.params
        self.pos: list[Vec] = [(float(x), float(y), float(z)) for x, y, z in engine.pos]
        self.vel: list[Vec] = [(float(x), float(y), float(z)) for x, y, z in engine.vel]
        self.swarm = [int(s) for s in f.swarm]
        self.goal: list[Vec] = [(float(x), float(y), float(z)) for x, y, z in f.goal]
        self.fixed_wing = [bool(b) for b in f.fixed_wing]
        self.active = [int(i) for i in np.flatnonzero(engine.active)]
        self.latched = {(int(k) // n, int(k) % n) for k in engine.latch_keys}

    def step(self) -> None:
        """Advance every active UAV by one dt, then drop swarms whose centroid reached the goal."""
        p = self.params
        pos, vel, swarm = self.pos, self.vel, self.swarm
        new_vel: dict[int, Vec] = {}
        latched: set[tuple[int, int]] = set()
        q = p.avoidance
        assert isinstance(q, PaperParams), "the loop implements the paper rule only"
        k_cpa = p.rule.gains(q, p)["k_cpa"]
        for i in self.active:
            pi, vi, si = pos[i], vel[i], swarm[i]
            sep = ali = cen = cpa = (0.0, 0.0, 0.0)
            n_rep = n_flock = n_cpa = 0
            for j in self.active:
                if j == i:
                    continue
                rel = _sub(pos[j], pi)
                r = _norm(rel)
                repulse = False
                if swarm[j] == si:
                    if r < p.D_safe1:
                        v_rel = _sub(vel[j], vi)
                        if p.alignment_mode == "plain":
                            a_ij = v_rel
                        else:
                            speed_rel = _norm(v_rel)
                            allowed = max(p.v_tor, _braking(r - p.r0_tor, p.a_tor, p.k_tor))
                            excess = speed_rel - allowed
                            gain = p.C_tor * excess / speed_rel if excess > 0.0 and speed_rel > 0 else 0.0
                            a_ij = _scale(gain, v_rel)
                        ali, cen, n_flock = _add(ali, a_ij), _add(cen, rel), n_flock + 1
                        repulse = r < p.d_sep
                elif r < p.D_safe2:
                    v_rel = _sub(vel[j], vi)
                    vv = _dot(v_rel, v_rel)
                    moving = vv >= 1e-12
                    tau = -_dot(rel, v_rel) / vv if moving else math.inf
                    miss = _add(rel, _scale(tau if moving else 0.0, v_rel))
                    thr = p.d0 + (q.m_off if (i, j) in self.latched else q.m_on)
                    if moving and 0.0 < tau <= p.tau_h and _norm(miss) < thr:
                        latched.add((i, j))
                        e = _cpa_direction(rel, vi, vel[j], miss, si, swarm[j], q)
                        mag = k_cpa * _psi(r, p.D_safe2, p.r_min)
                        if q.magnitude == "eq32_literal":
                            h = _cross(vi, vel[j])
                            hn = _norm(h)
                            sin_a = hn / max(_norm(vi) * _norm(vel[j]), _EPS)
                            mag = mag * sin_a * (abs(_dot(h, rel)) / max(hn, _EPS)) / max(r, p.r_min)
                        cpa, n_cpa = _add(cpa, _scale(mag, e)), n_cpa + 1
                    else:
                        repulse = p.inter_sep_net and r < p.d0
                if repulse:
                    away = _scale(-1.0 / max(r, p.r_min), rel)
                    sep, n_rep = _add(sep, _scale(p.k * _psi(r, p.d_sep, p.r_min), away)), n_rep + 1
            sep = _scale(1.0 / max(n_rep, 1), sep)
            ali = _scale(1.0 / max(n_flock, 1), ali)
            cen = _scale(1.0 / max(n_flock, 1), cen)
            cpa = _scale(1.0 / max(n_cpa, 1), cpa)
            to_goal = _sub(self.goal[i], pi)
            tar = _unit(to_goal) if p.target_mode == "unit" else to_goal
            repulsion = _add(sep, cpa)
            if p.combine == "exclusive" and n_cpa > 0:
                v_des = _add(vi, _scale(p.w1, repulsion))
            else:
                v_des = _add(
                    _add(_scale(p.w1, repulsion), _scale(p.w2, ali)),
                    _add(_scale(p.w3, cen), _scale(p.w4, tar)),
                )
            new_vel[i] = _constrain(vi, v_des, self.fixed_wing[i], p)
        for i, v in new_vel.items():
            vel[i] = v
            pos[i] = _add(pos[i], _scale(p.dt, v))
        self.latched = latched
        self._remove_arrived()

    def _remove_arrived(self) -> None:
        members: dict[int, list[int]] = {}
        for i in self.active:
            members.setdefault(self.swarm[i], []).append(i)
        gone: set[int] = set()
        for uavs in members.values():
            c = [sum(self.pos[i][a] for i in uavs) / len(uavs) for a in range(3)]
            if _norm(_sub((c[0], c[1], c[2]), self.goal[uavs[0]])) < self.params.goal_radius:
                gone.update(uavs)
        if gone:
            self.active = [i for i in self.active if i not in gone]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (N, 3) as arrays, for comparison with the engine."""
        return np.array(self.pos), np.array(self.vel)
