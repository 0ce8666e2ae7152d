"""The optimisation objective: docs/spec/model.md §4.2 fitness plus dominating safety terms.

Per scene s (`batched_scoring.run_score`): F_s (analysis.fitness.fitness, eq 23–24); the inter-swarm
safety of analysis.separation (V_s pair-steps of different swarms with d_ij < d0, penalty
P_s = Σ (d0 − d_ij)/d0 over them); and its intra-swarm safety (U_s pair-steps of the *same* swarm
with d_ij < d0 at t ≥ INTRA_SETTLE_S = 20 s, acceptance A2 of docs/spec/model.md §5.3, penalty Q_s likewise).
Over the M scenes of an evaluation (maximised):

    J = mean_s F_s − 2·(n_v + n_u) − mean_s σ(P_s + Q_s),    σ(P) = P/(1 + P) ∈ [0, 1)

with n_v = #{s : V_s > 0}, n_u = #{s : U_s > 0}, and F_s = F_eq23 · G_s, where G_s = F1(η_s, 0.9, 0.3)
(eq 20) rewards progress to the goal: η_s is the mean over UAVs of (|p(0) − g| − |p(last) − g|) /
(v0 · flight time), 1 for a straight flight at cruise speed. Without G the §4.2 fitness is maximal for a
flock that ignores its target (w4 → 0, alignment ≫), and CMA-ES finds that optimum.

**Why an intra-swarm term.** ξ_col of eq 16 already counts intra-swarm pairs inside d_col, but only as
a mean over all pairs and samples: a brief squeeze of one swarm during an avoidance manoeuvre costs
F (F2 is sharp) on *that* scene only, which the mean over many scenes dilutes. Guarding only
inter-swarm pairs lets CMA-ES trade intra-swarm spacing for an aggressive CPA response (k_cpa,
D_safe2, tau_h on their upper bounds) that squeezes one swarm's members to a few metres in
paper-4. Counting intra-swarm intrusions after the self-organisation phase like inter-swarm ones
forbids that trade.

Because F̄ ∈ [0, 1] and σ̄ ∈ [0, 1), each extra violating scene costs more than any possible gain in
F̄ and depth: J is lexicographic in (fewer violating scenes, then F̄ − σ̄). σ is 0 iff the scene is
safe and grows with the depth and duration of the intrusion, which gives CMA-ES a gradient inside a
violation plateau.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from zenswarm.analysis.fitness import F1
from zenswarm.optimize.batched_scoring import RunScore, run_score, run_scores
from zenswarm.trajectory import Trajectory

GOAL_ETA = (0.9, 0.3)
"""G = F1(η, 0.9, 0.3): 1 at η ≥ 0.9, 0 at η ≤ 0.6 (η = goal progress per distance flown at v0)."""
VIOLATION_COST = 2.0
"""Cost of one violating scene in J (> the range of F̄ − σ̄, i.e. dominating)."""


@dataclass(frozen=True, slots=True)
class SceneResult:
    """Outcome of one scene: fitness F, inter-swarm violations (pair-steps), penalty, min distance [m]."""

    name: str
    kind: str
    n_uavs: int
    steps: int
    F: float
    violations: int
    penalty: float
    min_inter_m: float
    F_paper: float = math.nan
    """The eq 23 fitness alone (F = F_paper · goal factor)."""
    eta: float = math.nan
    """Goal progress η (see module docstring)."""
    intra_violations: int = 0
    """Same-swarm pair-steps with d_ij < d0 at t ≥ analysis.separation.INTRA_SETTLE_S."""
    intra_penalty: float = 0.0
    min_intra_m: float = math.inf
    """Smallest same-swarm distance at t ≥ INTRA_SETTLE_S [m] (inf if no such pair)."""

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["min_inter_m"] = None if math.isinf(self.min_inter_m) else self.min_inter_m
        d["min_intra_m"] = None if math.isinf(self.min_intra_m) else self.min_intra_m
        return d


def goal_progress(traj: Trajectory) -> float:
    """η: mean over UAVs of (distance to goal gained) / (v0 · time flown); 1 = straight at cruise speed."""
    ok = np.isfinite(traj.position[..., 0])  # (T, N)
    etas = []
    for n in range(ok.shape[1]):
        rows = np.flatnonzero(ok[:, n])
        if len(rows) < 2:
            continue
        first, last = traj.position[rows[0], n], traj.position[rows[-1], n]
        gained = float(np.linalg.norm(first - traj.target[n]) - np.linalg.norm(last - traj.target[n]))
        etas.append(gained / (traj.params.v0 * (rows[-1] - rows[0]) * traj.params.dt))
    return math.fsum(etas) / len(etas) if etas else math.nan


def scene_result(traj: Trajectory, kind: str, score: RunScore) -> SceneResult:
    """The `SceneResult` of a run from its scores: F = F_paper · G(η) (NaN counts as 0)."""
    f = 0.0 if math.isnan(score.F_paper) else float(score.F_paper)
    eta = goal_progress(traj)
    g = 0.0 if math.isnan(eta) else float(F1(eta, *GOAL_ETA))
    return SceneResult(
        name=traj.scenario,
        kind=kind,
        n_uavs=len(traj.ids),
        steps=traj.steps,
        F=f * g,
        violations=score.inter.violations,
        penalty=score.inter.penalty,
        min_inter_m=score.inter.min_distance,
        F_paper=f,
        eta=eta,
        intra_violations=score.intra.violations,
        intra_penalty=score.intra.penalty,
        min_intra_m=score.intra.min_distance,
    )


def score_trajectory(traj: Trajectory, kind: str) -> SceneResult:
    """F and inter-/intra-swarm safety of one recorded run (its params give d0, d_col, a_up, v_flock,
    v_up)."""
    return scene_result(traj, kind, run_score(traj))


def score_trajectories(trajs: list[Trajectory], kinds: list[str]) -> list[SceneResult]:
    """`score_trajectory` of each trajectory (bit-equal), the pair work batched (`batched_scoring`)."""
    return [scene_result(tr, k, s) for tr, k, s in zip(trajs, kinds, run_scores(trajs), strict=True)]


@dataclass(frozen=True, slots=True)
class Summary:
    """Aggregate over scenes: objective J, mean F, violating scenes, worst inter/intra-swarm distance [m].

    `violating_scenes` counts inter-swarm violations only; `intra_violating_scenes` the A2 ones.
    """

    J: float
    F_mean: float
    F_paper_mean: float
    scenes: int
    violating_scenes: int
    violations: int
    safety_mean: float
    min_inter_m: float
    intra_violating_scenes: int = 0
    intra_violations: int = 0
    min_intra_m: float = math.inf

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("min_inter_m", "min_intra_m"):
            d[key] = None if math.isinf(d[key]) else d[key]
        return d


def summarize(results: list[SceneResult]) -> Summary:
    """J and friends over `results` (J as in the module docstring); sums in scene order (math.fsum)."""
    m = len(results)
    if m == 0:
        return Summary(math.nan, math.nan, math.nan, 0, 0, 0, 0.0, math.inf)
    f_mean = math.fsum(r.F for r in results) / m
    pen = [r.penalty + r.intra_penalty for r in results]
    s_mean = math.fsum(x / (1.0 + x) for x in pen) / m
    n_v = sum(1 for r in results if r.violations > 0)
    n_u = sum(1 for r in results if r.intra_violations > 0)
    return Summary(
        J=f_mean - VIOLATION_COST * (n_v + n_u) - s_mean,
        F_mean=f_mean,
        F_paper_mean=math.fsum(r.F_paper for r in results) / m,
        scenes=m,
        violating_scenes=n_v,
        violations=sum(r.violations for r in results),
        safety_mean=s_mean,
        min_inter_m=min((r.min_inter_m for r in results), default=math.inf),
        intra_violating_scenes=n_u,
        intra_violations=sum(r.intra_violations for r in results),
        min_intra_m=min((r.min_intra_m for r in results), default=math.inf),
    )
