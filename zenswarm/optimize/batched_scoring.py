"""The optimiser's scores of runs: fitness F (eq 23) and inter-/intra-swarm `Safety`, one run or batched.

`run_score(traj)` is the definition (`analysis.fitness.fitness`, `analysis.separation`);
`run_scores(trajs)` the fused fast path the optimiser uses: one distance computation per pair and
sample for all scores.

`run_scores(trajs)` gives exactly `run_score` of each trajectory (tested bit for bit), for many
trajectories at once. Trajectories of equal N and swarm partition are concatenated along the
sample axis; per unordered pair (i < j) and sample, d_ij = sqrt(((0 + dx²) + dy²) + dz²) with
dx = x_j − x_i is computed once (the rounding of `analysis.fitness.pair_distance_matrix`, which is
symmetric in i, j) and serves ξ_col, the inter- and the intra-swarm safety. Each reduction is
reproduced with the analysis' own rounding:

* ξ_col(t): Σ Θ(d_col − d_ij) over ordered pairs is a sum of halves, exact in any order, so it is
  2·#{d < d_col} + #{d = d_col} over unordered active pairs; the division is the same operation.
* ξ_cor(t): the cosines are ((0 + ux_i ux_j) + uy_i uy_j) + uz_i uz_j of the same unit vectors (same
  `einsum` speed); their sum over the (N, N) matrix is numpy's pairwise summation of the N² entries
  in row-major order (`analysis.fitness.pairwise_sum`: < 8 entries sequential from 0, ≤ 128
  entries eight strided accumulators, otherwise halved at a multiple of 8), with the zero entries
  (diagonal, other swarms) skipped — adding +0 changes no partial sum, and no cosine is −0.
* ξ_vel(t), n_act, the pair counts: the same numpy calls on the same per-sample layout.
* On the compiled path (`compiled.default_path`) the pair pass (distances, ξ_col's counts, the
  cosines and their pairwise sum, the safety counts and minima) is one loop per sample
  (`compiled.score_pairs`) with the same operations in the same order; the speeds stay numpy's.
* Means over samples: `math.fsum` (correctly rounded) of the counted samples, as `_mean_counted`.
* Violation counts and minima are order-free; a penalty sum is re-done with the layout and the
  `time_chunks` blocks of `analysis.separation` (and its `intrusion_penalty`), only for the scenes
  that have a violation; the settle time of the intra-swarm terms is `analysis.separation.settled`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from zenswarm.analysis.fitness import OrderParameters, fitness, fitness_from_order, pairwise_sum, time_chunks
from zenswarm.analysis.separation import Safety, intrusion_penalty, settled, trajectory_separation
from zenswarm.compiled import default_path, score_pairs
from zenswarm.trajectory import Trajectory


@dataclass(frozen=True, slots=True)
class RunScore:
    """F_paper: the eq 23 fitness of a run (NaN where undefined); inter: inter-swarm `Safety` over
    every sample; intra: same-swarm `Safety` at t ≥ INTRA_SETTLE_S (A2). Distances in m."""

    F_paper: float
    inter: Safety
    intra: Safety


def run_score(traj: Trajectory) -> RunScore:
    """The scores of one recorded run (its params give d0, d_col, a_up, v_flock, v_up)."""
    p = traj.params
    sep = trajectory_separation(traj)
    return RunScore(
        fitness(traj.position, traj.velocity, traj.swarm, p).F, sep.inter_safety(), sep.intra_safety()
    )


_CHUNK_PAIR_SAMPLES = 1 << 17
"""Pair-samples per chunk of the batched scoring (128 k float64 = 1 MB per pair array)."""


def _add(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return b
    if b is None:
        return a
    out: np.ndarray = a + b
    return out


def _fsum_mean(x: np.ndarray, empty: float) -> float:
    ok = x[np.isfinite(x)]
    return math.fsum(ok.tolist()) / ok.size if ok.size else empty


def _penalty_exact(dist_pt: np.ndarray, d0: float, chunks: list[slice]) -> float:
    """Σ (d0 − d)/d0 over d < d0 of `dist_pt` (T, P), per block `chunks` as `analysis.separation`."""
    penalty = 0.0
    for sl in chunks:
        dist = dist_pt[sl]
        penalty += intrusion_penalty(dist[dist < d0], d0)  # NaN (absent) compares False
    return penalty


def _pair_rows(n: int) -> list[int]:
    """Start row of focal UAV i's pairs (i, i+1..n−1) in `np.triu_indices(n, 1)` order, for i = 0..n−1."""
    return [0, *np.cumsum([n - 1 - i for i in range(n)]).tolist()]


def _pair_op(x: np.ndarray, op: Any, rows: list[int], out: np.ndarray) -> np.ndarray:
    """out[pair (i, j)] = op(x[j], x[i]) for the i < j pairs of x (N, S), rows in triu order."""
    for i in range(len(x) - 1):
        op(x[i + 1 :], x[i], out=out[rows[i] : rows[i + 1]])
    return out


def _score_group(trajs: list[Trajectory], codes: np.ndarray) -> list[RunScore]:
    """`run_score` of trajectories with N UAVs and swarm label codes `codes` (N,)."""
    n = len(codes)
    lengths = [len(tr.t) for tr in trajs]
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    position = np.concatenate([tr.position for tr in trajs])  # (S, N, 3)
    velocity = np.concatenate([tr.velocity for tr in trajs])
    s_all = len(position)
    iu, ju = np.triu_indices(n, 1)
    n_p = len(iu)
    rows = _pair_rows(n)
    same = codes[iu] == codes[ju]
    all_same = bool(same.all())
    s_idx = np.flatnonzero(same)
    inter = np.flatnonzero(~same)
    d_col, d0 = trajs[0].params.d_col, trajs[0].params.d0  # equal within a group
    row_of = np.full((n, n), -1, dtype=np.int64)
    row_of[iu[s_idx], ju[s_idx]] = np.arange(len(s_idx))
    row_of[ju[s_idx], iu[s_idx]] = np.arange(len(s_idx))
    flat = row_of.ravel().tolist()
    swarm_cols = [codes == c for c in np.unique(codes)]
    t_all = np.concatenate([tr.t for tr in trajs])
    dist = np.empty((n_p, s_all))  # kept for the (rare) exact penalty sums
    col, cor, vel = np.empty(s_all), np.empty(s_all), np.empty(s_all)
    cnt_i, cnt_s = np.zeros(s_all, dtype=np.int64), np.zeros(s_all, dtype=np.int64)
    min_i, min_s = np.full(s_all, np.inf), np.full(s_all, np.inf)
    step = max(256, _CHUNK_PAIR_SAMPLES // max(n_p, 1))  # samples per chunk: pair arrays stay in cache
    compiled_pass = default_path() == "compiled"
    for c0 in range(0, s_all, step):
        sl = slice(c0, min(c0 + step, s_all))
        pos_c, vel_c = position[sl], velocity[sl]
        m = len(pos_c)
        dc = dist[:, sl]
        if compiled_pass:  # the pair pass in one compiled loop (the same roundings, see above)
            act = np.isfinite(pos_c).all(axis=2) & np.isfinite(vel_c).all(axis=2)  # (m, N)
            v = np.where(act[..., None], vel_c, 0.0)
            n_act = act.sum(axis=1)
            n_pairs = n_act * (n_act - 1)
            speed = np.sqrt(np.einsum("tik,tik->ti", v, v))  # (m, N), the analysis' call on its layout
            risks, cos_sums = np.empty(m, dtype=np.int64), np.empty(m)
            score_pairs(
                pos_c,
                vel_c,
                speed,
                act,
                codes,
                d_col,
                d0,
                dc,
                risks,
                cos_sums,
                cnt_i[sl],
                min_i[sl],
                cnt_s[sl],
                min_s[sl],
            )
            col[sl] = np.where(n_pairs > 0, risks.astype(np.float64) / np.maximum(n_pairs, 1), np.nan)
            m_s = np.stack([act[:, w].sum(axis=1) for w in swarm_cols])  # active UAVs per swarm
            n_same = (m_s * (m_s - 1)).sum(axis=0)
            cor[sl] = np.where(n_same > 0, cos_sums / np.maximum(n_same, 1), np.nan)
            vel[sl] = np.where(
                n_act > 0, np.where(act, speed, 0.0).sum(axis=1) / np.maximum(n_act, 1), np.nan
            )
            continue
        # distances per unordered pair (i < j), pair-major (P, m); NaN where a position is missing
        xyz = np.ascontiguousarray(pos_c.transpose(2, 1, 0))  # (3, N, m)
        tmp = np.empty((n_p, m))
        for k in range(3):
            _pair_op(xyz[k], np.subtract, rows, tmp)  # x_j − x_i
            if k == 0:
                np.multiply(tmp, tmp, out=dc)
            else:
                np.multiply(tmp, tmp, out=tmp)
                dc += tmp
        np.sqrt(dc, out=dc)
        # order parameters per sample (as analysis.fitness.per_sample_coded)
        vxyz = np.ascontiguousarray(vel_c.transpose(2, 1, 0))  # (3, N, m)
        pos_fin_t = np.isfinite(xyz[0]) & np.isfinite(xyz[1]) & np.isfinite(xyz[2])  # (N, m)
        act_t = pos_fin_t & np.isfinite(vxyz[0]) & np.isfinite(vxyz[1]) & np.isfinite(vxyz[2])
        act = np.ascontiguousarray(act_t.T)  # (m, N), C order: the reductions below see the analysis' layout
        v = np.where(act[..., None], vel_c, 0.0)
        n_act = act_t.sum(axis=0)
        n_pairs = n_act * (n_act - 1)
        lt = dc < d_col  # NaN (missing position) compares False
        eq = dc == d_col
        if not (pos_fin_t == act_t).all():  # a position without a velocity: mask the pairs explicitly
            pact = _pair_op(act_t, np.logical_and, rows, np.empty((n_p, m), dtype=np.bool_))
            lt &= pact
            eq &= pact
        risk = 2 * np.count_nonzero(lt, axis=0)
        if eq.any():
            risk = risk + np.count_nonzero(eq, axis=0)
        col[sl] = np.where(n_pairs > 0, risk.astype(np.float64) / np.maximum(n_pairs, 1), np.nan)
        speed = np.sqrt(np.einsum("tik,tik->ti", v, v))  # (m, N), the analysis' call on its layout
        sp_t = np.ascontiguousarray(speed.T)
        moving, sp_floor = sp_t > 1e-9, np.maximum(sp_t, 1e-9)
        # û = v/|v| where |v| > 1e−9, else 0; NaN velocity rows are inactive (|v| = 0 there)
        uvw = [np.where(moving, vxyz[k] / sp_floor, 0.0) for k in range(3)]  # (N, m) each
        cos = np.empty((n_p, m))
        _pair_op(uvw[0], np.multiply, rows, cos)
        cos += 0.0  # the analysis starts from zeros: 0 + x turns −0 into +0
        for k in (1, 2):
            _pair_op(uvw[k], np.multiply, rows, tmp)
            cos += tmp
        cs = cos if all_same else cos[s_idx]

        def entry(f: int, cs: np.ndarray = cs) -> np.ndarray | None:
            r = flat[f]
            return None if r < 0 else cs[r]

        cos_sum = pairwise_sum(entry, _add, 0, n * n)
        if cos_sum is None:
            cos_sum = np.zeros(m)
        m_s = np.stack([act_t[w].sum(axis=0) for w in swarm_cols])  # active UAVs per swarm
        n_same = (m_s * (m_s - 1)).sum(axis=0)
        cor[sl] = np.where(n_same > 0, cos_sum / np.maximum(n_same, 1), np.nan)
        vel[sl] = np.where(n_act > 0, np.where(act, speed, 0.0).sum(axis=1) / np.maximum(n_act, 1), np.nan)
        # safety: per-sample violation counts and minima (NaN-free: fmin skips missing pairs)
        for idx, cnt, mn in ((inter, cnt_i, min_i), (s_idx, cnt_s, min_s)):
            if len(idx) == 0:
                continue
            d = dc if len(idx) == n_p else dc[idx]
            cnt[sl] = np.count_nonzero(d < d0, axis=0)
            lo = np.fmin.reduce(d, axis=0)
            mn[sl] = np.where(np.isnan(lo), np.inf, lo)
    late = settled(t_all)
    d_inter = dist[inter]
    d_same = dist if all_same else dist[s_idx]
    out = []
    for b, tr in enumerate(trajs):
        a, e = int(starts[b]), int(starts[b + 1])
        p = tr.params
        order = OrderParameters(
            _fsum_mean(col[a:e], 0.0), _fsum_mean(cor[a:e], math.nan), _fsum_mean(vel[a:e], math.nan)
        )
        f = fitness_from_order(order, p).F
        chunks = time_chunks(e - a, n)  # the blocks of analysis.separation.trajectory_separation
        # inter-swarm, every sample
        s_inter = Safety(0, 0.0, math.inf)
        if len(inter):
            nv = int(cnt_i[a:e].sum())
            pen = _penalty_exact(d_inter[:, a:e].T, d0, chunks) if nv else 0.0
            s_inter = Safety(nv, pen, float(min_i[a:e].min()))
        # intra-swarm from the settle time on (a suffix of the samples: t increases)
        s_intra = Safety(0, 0.0, math.inf)
        keep = np.flatnonzero(late[a:e])
        if len(s_idx) and len(keep):
            k0 = int(keep[0])
            nu = int(cnt_s[a + k0 : e].sum())
            late_chunks = [slice(max(sl.start, k0), sl.stop) for sl in chunks if sl.stop > k0]
            pen = _penalty_exact(d_same[:, a:e].T, d0, late_chunks) if nu else 0.0
            s_intra = Safety(nu, pen, float(min_s[a + k0 : e].min()))
        out.append(RunScore(f, s_inter, s_intra))
    return out


def run_scores(trajs: list[Trajectory]) -> list[RunScore]:
    """`run_score` of each trajectory (bit-equal), with the pair work batched (see the module doc)."""
    groups: dict[tuple[float, ...], list[int]] = {}
    codes_of: dict[tuple[float, ...], np.ndarray] = {}
    for b, tr in enumerate(trajs):
        codes = np.unique(np.asarray(tr.swarm), return_inverse=True)[1].astype(np.int64).ravel()
        key = (tr.params.d0, tr.params.d_col, *codes.tolist())
        groups.setdefault(key, []).append(b)
        codes_of[key] = codes
    out: list[RunScore | None] = [None] * len(trajs)
    for key, members in groups.items():
        for b, score in zip(members, _score_group([trajs[b] for b in members], codes_of[key]), strict=True):
            out[b] = score
    return [r for r in out if r is not None]
