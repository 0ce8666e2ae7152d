"""The optimisation objective: model.md §4.2 fitness plus a dominating inter-swarm safety term.

Per scene s: F_s (analysis.fitness.fitness, eq 23–24) and the inter-swarm safety of
analysis.fitness.safety: V_s pair-steps with d_ij < d0 and the penalty P_s = Σ (d0 − d_ij)/d0 over
them. Over the M scenes of an evaluation (maximised):

    J = mean_s F_s − 2·n_v − mean_s σ(P_s),    n_v = #{s : V_s > 0},   σ(P) = P/(1 + P) ∈ [0, 1)

with F_s = F_eq23 · G_s, where G_s = F1(η_s, 0.9, 0.3) (eq 20) rewards progress to the goal:
η_s is the mean over UAVs of (|p(0) − g| − |p(last) − g|) / (v0 · flight time), 1 for a straight
flight at cruise speed. Without G the §4.2 fitness is maximal for a flock that ignores its target
(w4 → 0, alignment ≫): a first 30-generation run found exactly that.

Because F̄ ∈ [0, 1] and σ̄ ∈ [0, 1), each extra violating scene costs more than any possible gain in
F̄ and depth: J is lexicographic in (fewer violating scenes, then F̄ − σ̄). σ(P) is 0 iff the scene is
safe and grows with the depth and duration of the intrusion, which gives CMA-ES a gradient inside a
violation plateau. Single-swarm scenes have no inter-swarm pairs, so there J = F̄.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from analysis.fitness import F1, fitness, safety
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

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["min_inter_m"] = None if math.isinf(self.min_inter_m) else self.min_inter_m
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


def score_trajectory(traj: Trajectory, kind: str) -> SceneResult:
    """F and inter-swarm safety of one recorded run (its params give d0, d_col, a_up, v_flock, v_up)."""
    p = traj.params
    f = fitness(traj.position, traj.velocity, traj.swarm, p).F
    f = 0.0 if math.isnan(f) else float(f)
    eta = goal_progress(traj)
    g = 0.0 if math.isnan(eta) else float(F1(eta, *GOAL_ETA))
    s = safety(traj.position, traj.swarm, p.d0)
    return SceneResult(
        name=traj.scenario,
        kind=kind,
        n_uavs=len(traj.ids),
        steps=traj.steps,
        F=f * g,
        violations=s.violations,
        penalty=s.penalty,
        min_inter_m=s.min_distance,
        F_paper=f,
        eta=eta,
    )


@dataclass(frozen=True, slots=True)
class Summary:
    """Aggregate over scenes: objective J, mean F, violating scenes, worst inter-swarm distance [m]."""

    J: float
    F_mean: float
    F_paper_mean: float
    scenes: int
    violating_scenes: int
    violations: int
    safety_mean: float
    min_inter_m: float

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["min_inter_m"] = None if math.isinf(self.min_inter_m) else self.min_inter_m
        return d


def summarize(results: list[SceneResult]) -> Summary:
    """J and friends over `results` (J as in the module docstring); sums in scene order (math.fsum)."""
    m = len(results)
    if m == 0:
        return Summary(math.nan, math.nan, math.nan, 0, 0, 0, 0.0, math.inf)
    f_mean = math.fsum(r.F for r in results) / m
    s_mean = math.fsum(r.penalty / (1.0 + r.penalty) for r in results) / m
    n_v = sum(1 for r in results if r.violations > 0)
    return Summary(
        J=f_mean - VIOLATION_COST * n_v - s_mean,
        F_mean=f_mean,
        F_paper_mean=math.fsum(r.F_paper for r in results) / m,
        scenes=m,
        violating_scenes=n_v,
        violations=sum(r.violations for r in results),
        safety_mean=s_mean,
        min_inter_m=min((r.min_inter_m for r in results), default=math.inf),
    )
