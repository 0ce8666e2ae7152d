"""Instrumented re-run of one scene for the avoidance study (not product code).

`run_instrumented(scenario)` runs the product `zenswarm.engine.simulate` with `decide` wrapped (so
the run is the product run) and records, per step and UAV, what the paper's CPA rule did:

* `threats`  |O_i|, the number of simultaneous CPA threats;
* `push`     f_cpa,i = mean_j k ψ(r_ij; D_safe2) ê_ij (before w1), the net CPA push;
* `push_abs` Σ_j |k ψ ê_ij| / |O_i|, the mean push magnitude; |push|/push_abs is the
  *coherence* (1: the pairwise pushes agree, 0: they cancel);
* `turn`     the angle between v(n−1) and v(n) [rad] (turn-rate saturation at θ_max);
* `des_turn` the angle between v(n−1) and v_des (what the rule asked for);
* per ordered inter-swarm pair within D_safe2, on request (`pairs`): r, τ, d_CPA, latch, class, ê.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zenswarm.model import Fleet, decide
from zenswarm.scenario import Scenario

CLASS_NAMES = ("crossing", "head-on", "overtake")


def psi(r: np.ndarray, reach: float, r_min: float) -> np.ndarray:
    """ψ(r; R) of eq 6 (docs/spec/model.md §2.2)."""
    return np.where(r <= reach, 1.0 / np.sqrt(np.maximum(r, r_min)) - 1.0 / np.sqrt(reach), 0.0)


def starboard(v: np.ndarray) -> np.ndarray:
    side = np.stack([v[:, 1], -v[:, 0], np.zeros(len(v))], axis=1)
    n = np.linalg.norm(side, axis=1)
    vertical = n < 1e-6 * np.linalg.norm(v, axis=1)
    return np.where(vertical[:, None], np.array([0.0, -1.0, 0.0]), side / np.maximum(n, 1e-12)[:, None])


def cpa_direction(
    rel: np.ndarray, vi: np.ndarray, vj: np.ndarray, miss: np.ndarray, si: np.ndarray, sj: np.ndarray, p: Any
) -> np.ndarray:
    """ê_ij of docs/spec/model.md §3.3 (rows = pairs): a copy of the spec, apart from the model's layout."""
    h = np.cross(vi, vj)
    hn = np.linalg.norm(h, axis=1)
    side = np.where(np.einsum("ij,ij->i", h, rel) >= 0.0, -1.0, 1.0)[:, None]
    crossing_dir = side * h / np.where(hn > 0, hn, 1.0)[:, None]
    speeds = np.linalg.norm(vi, axis=1) * np.linalg.norm(vj, axis=1)
    sin_a = np.where(speeds > 0, hn / np.where(speeds > 0, speeds, 1.0), 0.0)
    crossing = sin_a >= p.sin_min
    head_on = ~crossing & (np.einsum("ij,ij->i", vi, vj) < 0.0)
    right = starboard(vi)
    vi_hat = vi / np.maximum(np.linalg.norm(vi, axis=1), 1e-12)[:, None]
    m_perp = miss - np.einsum("ij,ij->i", miss, vi_hat)[:, None] * vi_hat
    mpn = np.linalg.norm(m_perp, axis=1)
    tie = np.where(si < sj, 1.0, -1.0)[:, None] * right
    over = np.where((mpn > p.overtake_miss_min)[:, None], -m_perp / np.maximum(mpn, 1e-12)[:, None], tie)
    return np.where(crossing[:, None], crossing_dir, np.where(head_on[:, None], right, over))


@dataclass
class Record:
    t: np.ndarray
    pos: np.ndarray  # (T, N, 3), NaN after arrival
    vel: np.ndarray
    threats: np.ndarray  # (T, N) int, step n's decision (state n-1 -> n), row 0 = 0
    push: np.ndarray  # (T, N, 3)
    push_abs: np.ndarray  # (T, N)
    turn: np.ndarray  # (T, N) rad
    des_turn: np.ndarray  # (T, N) rad
    swarm: np.ndarray  # (N,) int codes
    ids: list[str]
    labels: list[str]
    fixed_wing: np.ndarray
    arrival: dict[str, float | None]
    pair_log: dict[tuple[int, int], dict[str, list[Any]]] = field(default_factory=dict)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    c = np.einsum("ij,ij->i", a, b) / np.maximum(na * nb, 1e-12)
    return np.arccos(np.clip(c, -1.0, 1.0))


def run_instrumented(
    scenario: Scenario,
    pairs: list[tuple[int, int]] | None = None,
    decide_fn: Any = decide,
) -> Record:
    """Re-run `scenario` through `zenswarm.engine.simulate`, recording diagnostics of each decision.

    `zenswarm.engine.decide` is wrapped for the duration of the run (with `decide_fn = decide` the
    run is the product run). The active set is recovered from the swarm codes of the sub-fleet the
    engine passes (swarms are removed whole), so this does not depend on engine internals.
    """
    from zenswarm import engine as engine_module

    fleet = scenario.fleet()
    n = len(fleet.pos)
    p = scenario.params
    total = p.max_steps
    shape = (total + 1, n)
    threats = np.zeros(shape, dtype=np.int64)
    push = np.zeros((*shape, 3))
    push_abs = np.zeros(shape)
    des_turn = np.zeros(shape)
    want = set(pairs or [])
    log: dict[tuple[int, int], dict[str, list[Any]]] = {
        key: {k: [] for k in ("t", "r", "tau", "d_cpa", "latched", "cls", "e", "miss")} for key in want
    }
    step = [0]

    def recording(
        sub: Fleet, focal: np.ndarray, pi: np.ndarray, pj: np.ndarray, latched: np.ndarray, pp: Any
    ) -> Any:
        dec = decide_fn(sub, focal, pi, pj, latched, pp)
        step[0] += 1
        g = np.flatnonzero(np.isin(fleet.swarm, np.unique(sub.swarm)))
        assert len(g) == len(sub.pos)
        _diagnose(step[0], g, sub, pi, pj, dec, pp, want, log, threats, push, push_abs, des_turn)
        return dec

    original = engine_module.decide
    engine_module.decide = recording
    try:
        traj = engine_module.simulate(scenario)
    finally:
        engine_module.decide = original
    steps = traj.steps
    vel = traj.velocity
    turn = np.zeros((steps + 1, n))
    turn[1:] = np.stack([_angle(vel[k - 1], vel[k]) for k in range(1, steps + 1)])
    return Record(
        t=traj.t,
        pos=traj.position,
        vel=vel,
        threats=threats[: steps + 1],
        push=push[: steps + 1],
        push_abs=push_abs[: steps + 1],
        turn=turn,
        des_turn=des_turn[: steps + 1],
        swarm=fleet.swarm.copy(),
        ids=scenario.ids,
        labels=scenario.labels,
        fixed_wing=fleet.fixed_wing.copy(),
        arrival=dict(traj.arrival_time),
        pair_log=log,
    )


def _diagnose(
    k: int,
    g: np.ndarray,
    sub: Fleet,
    pi: np.ndarray,
    pj: np.ndarray,
    dec: Any,
    p: Any,
    want: set[tuple[int, int]],
    log: dict[tuple[int, int], dict[str, list[Any]]],
    threats: np.ndarray,
    push: np.ndarray,
    push_abs: np.ndarray,
    des_turn: np.ndarray,
) -> None:
    pos, vel = sub.pos, sub.vel
    rel = pos[pj] - pos[pi]
    r = np.linalg.norm(rel, axis=1)
    vi, vj = vel[pi], vel[pj]
    v_rel = vj - vi
    vv = np.einsum("ij,ij->i", v_rel, v_rel)
    tau = np.where(vv > 1e-12, -np.einsum("ij,ij->i", rel, v_rel) / np.maximum(vv, 1e-12), np.inf)
    miss = rel + v_rel * np.where(np.isfinite(tau), tau, 0.0)[:, None]
    in_o = dec.latched
    e_dir = cpa_direction(rel, vi, vj, miss, sub.swarm[pi], sub.swarm[pj], p)
    mag = p.k_cpa_effective * psi(r, p.D_safe2, p.r_min)
    term = mag[:, None] * e_dir
    m = len(g)
    cnt = np.bincount(pi[in_o], minlength=m)
    tot = np.stack([np.bincount(pi[in_o], weights=term[in_o, c], minlength=m) for c in range(3)], axis=1)
    absum = np.bincount(pi[in_o], weights=mag[in_o], minlength=m)
    div = np.maximum(cnt, 1)
    threats[k, g] = cnt
    push[k, g] = tot / div[:, None]
    push_abs[k, g] = absum / div
    # desired turn: rebuild v_des from the decision's own inputs (additive combination)
    des_turn[k, g] = _angle(vel, _v_des(sub, pi, pj, in_o, rel, r, term, p))
    if want:
        hn = np.linalg.norm(np.cross(vi, vj), axis=1)
        sin_a = hn / np.maximum(np.linalg.norm(vi, axis=1) * np.linalg.norm(vj, axis=1), 1e-12)
        cls = np.where(sin_a >= p.sin_min, 0, np.where(np.einsum("ij,ij->i", vi, vj) < 0, 1, 2))
        gi, gj = g[pi], g[pj]
        for q in np.flatnonzero(np.isin(gi, [a for a, _ in want])):
            key = (int(gi[q]), int(gj[q]))
            if key in want:
                entry = log[key]
                entry["t"].append(k * p.dt)
                entry["r"].append(float(r[q]))
                entry["tau"].append(float(tau[q]))
                entry["d_cpa"].append(float(np.linalg.norm(miss[q])))
                entry["latched"].append(bool(in_o[q]))
                entry["cls"].append(int(cls[q]))
                entry["e"].append(e_dir[q].copy())
                entry["miss"].append(miss[q].copy())


def _v_des(
    sub: Fleet,
    pi: np.ndarray,
    pj: np.ndarray,
    in_o: np.ndarray,
    rel: np.ndarray,
    r: np.ndarray,
    term: np.ndarray,
    p: Any,
) -> np.ndarray:
    """v_des of the additive combination (alignment omitted: w2·f_ali is < 0.1 % of w4)."""
    m = len(sub.pos)
    same = sub.swarm[pj] == sub.swarm[pi]
    in_s = same & (r < p.D_safe1)
    in_r = in_s & (r < p.d_sep)
    in_e = ~same & (r < p.d0) & ~in_o
    rep = in_r | in_e
    away = -rel / np.maximum(r, p.r_min)[:, None]
    f_rep = (p.k * psi(r, p.d_sep, p.r_min))[:, None] * away

    def mean(vals: np.ndarray, mask: np.ndarray) -> np.ndarray:
        c = np.maximum(np.bincount(pi[mask], minlength=m), 1)
        s = np.stack([np.bincount(pi[mask], weights=vals[mask, d], minlength=m) for d in range(3)], axis=1)
        return s / c[:, None]

    f_sep = mean(f_rep, rep)
    f_cpa = mean(term, in_o)
    f_cen = mean(rel, in_s)
    to_goal = sub.goal - sub.pos
    f_tar = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1), 1e-9)[:, None]
    return np.asarray(p.w1 * (f_sep + f_cpa) + p.w3 * f_cen + p.w4 * f_tar)
