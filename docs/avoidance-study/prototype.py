"""PROTOTYPE (not product code): a turn-aware, multi-threat velocity-selection avoidance rule.

Run:  nice -n 10 .venv/bin/python docs/avoidance-study/prototype.py runs/battery-s0 --json out.json

`decide_vo` has the signature of `zenswarm.model.decide` and is swapped in for it in the worker
processes (`zenswarm.engine.decide` is replaced before `simulate`). It keeps every intra-swarm term
and the flight constraints of the product (`zenswarm.model.constrain` is called unchanged) and
replaces only the paper's inter-swarm CPA push (§3.2–3.4) by the rule of README.md §5:

1. Candidates `u_c = v0·(cos γ cos(ψ_pref + δ), cos γ sin(ψ_pref + δ), sin γ)`, δ ∈ {0, ±10°, …, ±120°},
   γ ∈ {0, ±0.25, ±0.5} rad, plus the current velocity.
2. For every other-swarm UAV j within D_safe2 (all of them, not only the current threats) the miss
   distance of candidate u is predicted with the UAV's own turn limit: it first flies the chord
   `(v_i + u)/2` for the turn time `T = ∠(v_i, u)/ω_max` (ω_max = θ_max/dt), then `u`; j flies
   straight. `miss_i(u) = min_j min_{t∈[0,τ_h]} |p_ij(t)|`.
3. If the preferred velocity (toward the target) is safe, `miss_i(v_pref) ≥ d0 + b` (b = 5 m, 8 m
   while latched), nothing changes (the target term steers). Otherwise the UAV steers to
   `u* = argmin_c [ ∠(u_c, v_pref)² + 0.3·∠(u_c, v_i)² + 0.2·max(0, −δ) + 0.5·γ² ]`
   over the safe candidates (ties and near-ties broken toward starboard by the −δ term: a common
   right-of-way convention), or to the candidate with the largest miss when none is safe. `u*` takes
   the place of the target direction: `v_des = w1 f_sep + w2 f_ali + w3 f_cen + w4 û*`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from zenswarm.model import Decision, Fleet, braking_curve, constrain

BUFFER_ON = 5.0  # m over d0: planned miss distance
BUFFER_OFF = 8.0  # m over d0 while latched (hysteresis)
YAW_OFFSETS = np.radians(np.arange(-120, 121, 10, dtype=np.float64))
PITCHES = np.array([0.0, 0.25, -0.25, 0.5, -0.5])


def _psi(r: np.ndarray, reach: float, r_min: float) -> np.ndarray:
    return np.where(r <= reach, 1.0 / np.sqrt(np.maximum(r, r_min)) - 1.0 / math.sqrt(reach), 0.0)


def _mean(idx: np.ndarray, vals: np.ndarray, n: int) -> np.ndarray:
    c = np.maximum(np.bincount(idx, minlength=n), 1)
    s = np.stack([np.bincount(idx, weights=vals[:, d], minlength=n) for d in range(3)], axis=1)
    return s / c[:, None]


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    c = np.sum(a * b, axis=-1) / np.maximum(na * nb, 1e-12)
    return np.arccos(np.clip(c, -1.0, 1.0))


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over a leading axis of length 3 (component arrays: fast for small vectors)."""
    return np.asarray(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def _segment_min(p0: np.ndarray, rv: np.ndarray, t_end: np.ndarray) -> np.ndarray:
    """min_{t∈[0, t_end]} |p0 + rv·t|; vectors along axis 0 (3, ...)."""
    vv = _dot3(rv, rv)
    t = np.clip(-_dot3(p0, rv) / np.maximum(vv, 1e-12), 0.0, t_end)
    d = p0 + rv * t
    return np.sqrt(_dot3(d, d))


def predicted_miss(
    rel: np.ndarray, vi: np.ndarray, vj: np.ndarray, cand: np.ndarray, omega: float, horizon: float
) -> np.ndarray:
    """(Q, C) miss distances of pairs q (rel = p_j − p_i, (Q,3)) for i's candidates cand (Q, C, 3).

    i turns from v_i to u at ω_max (chord (v_i + u)/2 for T = ∠(v_i, u)/ω_max), then flies u;
    j flies straight at v_j.
    """
    u = np.moveaxis(cand, -1, 0)  # (3, Q, C)
    a = vi.T[:, :, None]  # (3, Q, 1)
    b = vj.T[:, :, None]
    p0 = rel.T[:, :, None]
    cos = _dot3(a, u) / np.maximum(np.sqrt(_dot3(a, a) * _dot3(u, u)), 1e-12)
    turn_t = np.minimum(np.arccos(np.clip(cos, -1.0, 1.0)) / omega, horizon)  # (Q, C)
    r1 = b - 0.5 * (a + u)
    d1 = _segment_min(p0, r1, turn_t)
    p1 = p0 + r1 * turn_t
    r2 = b - u
    d2 = _segment_min(p1, r2, horizon - turn_t)
    return np.minimum(d1, d2)


def candidates(pref: np.ndarray, vel: np.ndarray, v0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, 3) candidate velocities, their yaw offsets δ and pitches γ (C = 25·5 + 1)."""
    heading = np.arctan2(pref[:, 1], pref[:, 0])  # (M,)
    yaw = heading[:, None, None] + YAW_OFFSETS[None, :, None]  # (M, Y, 1)
    g = PITCHES[None, None, :]
    cand = np.stack(
        np.broadcast_arrays(np.cos(g) * np.cos(yaw), np.cos(g) * np.sin(yaw), np.sin(g) + 0 * yaw), axis=-1
    ).reshape(len(pref), -1, 3)
    delta = np.broadcast_to(YAW_OFFSETS[:, None], (len(YAW_OFFSETS), len(PITCHES))).reshape(-1)
    gamma = np.broadcast_to(PITCHES[None, :], (len(YAW_OFFSETS), len(PITCHES))).reshape(-1)
    cur = vel / np.maximum(np.linalg.norm(vel, axis=1), 1e-9)[:, None]
    cand = np.concatenate([v0 * cand, v0 * cur[:, None, :]], axis=1)
    return cand, np.append(delta, 0.0), np.append(gamma, 0.0)


def decide_vo(
    fleet: Fleet, focal: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray, latched: np.ndarray, p: Any
) -> Decision:
    """The prototype rule (module docstring); same contract as `zenswarm.model.decide`."""
    n = len(fleet.pos)
    pos, vel, swarm = fleet.pos, fleet.vel, fleet.swarm
    rel = pos[pair_j] - pos[pair_i]
    r = np.linalg.norm(rel, axis=1)
    same = swarm[pair_j] == swarm[pair_i]
    in_s = same & (r < p.D_safe1)
    in_r = in_s & (r < p.d_sep)
    other = ~same & (r < p.D_safe2)
    v_rel = vel[pair_j] - vel[pair_i]

    # intra-swarm terms exactly as the model (§2)
    if p.alignment_mode == "plain":
        a_ij = v_rel
    else:
        sr = np.linalg.norm(v_rel, axis=1)
        allowed = np.maximum(p.v_tor, braking_curve(r - p.r0_tor, p.a_tor, p.k_tor))
        ex = sr - allowed
        a_ij = np.where(ex > 0, p.C_tor * ex / np.where(sr > 0, sr, 1.0), 0.0)[:, None] * v_rel
    f_ali = _mean(pair_i[in_s], a_ij[in_s], n)
    f_cen = _mean(pair_i[in_s], rel[in_s], n)
    to_goal = fleet.goal - pos
    f_tar = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1), 1e-9)[:, None]

    # the prototype avoidance: which pairs make the preferred velocity unsafe?
    omega = p.theta_max / p.dt
    q = np.flatnonzero(other)
    in_o = np.zeros(len(r), dtype=np.bool_)
    direction = f_tar.copy()
    threats = np.zeros(n, dtype=np.int64)
    if len(q):
        qi = pair_i[q]
        pref_q = p.v0 * f_tar[qi][:, None, :]
        miss_pref = predicted_miss(rel[q], vel[qi], vel[pair_j[q]], pref_q, omega, p.tau_h)[:, 0]
        thr = p.d0 + np.where(latched[q], BUFFER_OFF, BUFFER_ON)
        bad = miss_pref < thr
        in_o[q[bad]] = True
        threats = np.bincount(qi[bad], minlength=n)
        conflicted = np.flatnonzero(threats > 0)
        if len(conflicted):
            cand, delta, gamma = candidates(f_tar[conflicted], vel[conflicted], p.v0)
            slot = np.full(n, -1)
            slot[conflicted] = np.arange(len(conflicted))
            use = slot[qi] >= 0  # all other-swarm neighbours of the conflicted UAVs
            qq, si = q[use], slot[qi[use]]
            miss = predicted_miss(rel[qq], vel[pair_i[qq]], vel[pair_j[qq]], cand[si], omega, p.tau_h)
            worst = np.full((len(conflicted), cand.shape[1]), np.inf)
            np.minimum.at(worst, si, miss)
            dev = _angle(cand, p.v0 * f_tar[conflicted][:, None, :]) ** 2
            smooth = 0.3 * _angle(cand, vel[conflicted][:, None, :]) ** 2
            cost = dev + smooth + 0.2 * np.maximum(0.0, -delta)[None, :] + 0.5 * gamma[None, :] ** 2
            unsafe = worst < p.d0 + BUFFER_ON
            cost = cost + unsafe * (1e3 + 1e2 * np.maximum(0.0, p.d0 + BUFFER_ON - np.minimum(worst, 1e6)))
            best = np.argmin(cost, axis=1)
            chosen = cand[np.arange(len(conflicted)), best]
            direction[conflicted] = chosen / p.v0

    # safety net (§3.5) for other-swarm UAVs inside d0 that are not latched
    in_e = other & ~in_o & (r < p.d0) if p.inter_sep_net else np.zeros_like(in_o)
    rep = in_r | in_e
    away = -rel / np.maximum(r, p.r_min)[:, None]
    f_sep = _mean(pair_i[rep], (p.k * _psi(r, p.d_sep, p.r_min))[rep, None] * away[rep], n)

    v_des = p.w1 * f_sep + p.w2 * f_ali + p.w3 * f_cen + p.w4 * direction
    v_des = v_des[focal]
    new_vel = constrain(vel[focal], v_des, fleet.fixed_wing[focal], p)
    return Decision(vel=new_vel, latched=in_o, threats=threats[focal].astype(np.int64))


def _worker(path: str, overrides: Any) -> dict[str, Any]:
    from zenswarm import engine
    from zenswarm.analysis.battery_run import evaluate_scene
    from zenswarm.scenario import load_scenario

    engine.decide = decide_vo
    return evaluate_scene(load_scenario(path, overrides))


def main() -> int:
    from zenswarm.analysis.battery_run import format_summary, format_table, run_battery, summarise

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--only", nargs="*", help="scene names (stems) to run")
    a = ap.parse_args()
    paths = sorted(a.dir.glob("*.toml"))
    if a.only:
        paths = [p for p in paths if p.stem in set(a.only)]
    done = [0]

    def progress(row: dict[str, Any]) -> None:
        done[0] += 1
        print(json.dumps(row), file=sys.stderr, flush=True)  # JSON lines: partial results are usable

    rows = run_battery(paths, None, a.workers, worker=_worker, on_done=progress)
    s = summarise(rows)
    print("PROTOTYPE rule 'vo' (docs/avoidance-study/prototype.py)")
    print(format_table(rows))
    print(format_summary(s, 15.0))
    if a.json:
        a.json.write_text(json.dumps({"rule": "prototype-vo", "summary": s, "scenes": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
