"""The paper's inter-swarm rule (`avoidance = "paper"`): a CPA push, exactly as docs/spec/model.md §3.

Per focal UAV i and other-swarm UAV j within D_safe2 (frame and units as in `zenswarm.model`):
the closest point of approach of the straight-line flights, τ = −p_ij·v_ij/|v_ij|² and
m = p_ij + v_ij τ; the pair is a threat (latched) when 0 < τ ≤ τ_h and |m| < d0 + m_on (d0 + m_off
while latched: hysteresis). The push k_cpa·ψ(r; D_safe2)·ê_ij, ê_ij the avoidance direction of
eq 32 with the corrected sign and the §3.3 head-on and overtaking fallbacks, is averaged over the
threats and joins the repulsion; other-swarm UAVs inside d0 that are not threats join the
ordinary repulsion (the safety net).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal

import msgspec
import numpy as np

from zenswarm.avoidance import Avoidance, AvoidanceParams, Encounter, closest_approach, no_threats
from zenswarm.bounds import Bound, NonNegative
from zenswarm.laws import psi
from zenswarm.vectors import EPS, F64, I64, cross, dot, mean_per_focal, norm, starboard_of, unit

if TYPE_CHECKING:
    from zenswarm.params import Params


class PaperParams(AvoidanceParams, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Parameters of the paper's CPA rule (docs/spec/model.md §7)."""

    rule: str = "paper"
    m_on: NonNegative = 0.5
    """Margin over d0 that switches the CPA force on [m]."""
    m_off: NonNegative = 3.0
    """Margin over d0 that keeps a latched CPA force on [m] (hysteresis)."""
    sin_min: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.5
    """sin of the angle below which an encounter is head-on/overtaking rather than crossing."""
    overtake_miss_min: NonNegative = 0.5
    """Perpendicular miss distance below which overtaking uses the label tie-break [m]."""
    k_cpa: NonNegative | None = None
    """CPA force gain [m^½·m/s]; None means equal to the repulsion gain `k` ('the same magnitude')."""
    direction: Literal["spec", "h_only"] = "spec"
    """Diagnostic ablation: 'h_only' is the paper-literal eq 32 direction without fallbacks."""
    magnitude: Literal["psi", "eq32_literal"] = "psi"
    """Diagnostic ablation: 'eq32_literal' multiplies by sin α · d_line / |p| (collides)."""

    docs: ClassVar[Mapping[str, tuple[str, str]]] = MappingProxyType(
        {
            "m_on": ("m", "margin over d0 that switches the CPA force on"),
            "m_off": ("m", "margin over d0 that keeps a latched CPA force on (hysteresis)"),
            "sin_min": ("-", "sin of the angle below which an encounter is head-on/overtaking, not crossing"),
            "overtake_miss_min": ("m", "perpendicular miss below which overtaking uses the label tie-break"),
            "k_cpa": ("m^½·m/s", "CPA force gain; unset: the repulsion gain k"),
            "direction": ("-", "diagnostic ablation: h_only is the paper-literal eq 32 direction"),
            "magnitude": ("-", "diagnostic ablation: eq32_literal multiplies by sin α · d_line / |p|"),
        }
    )

    def __post_init__(self) -> None:
        if self.m_off < self.m_on:
            raise ValueError(f"m_off ({self.m_off}) must be >= m_on ({self.m_on}) for the hysteresis")


class PaperRule:
    """The paper's CPA push (see the module docstring)."""

    name = "paper"
    params = PaperParams
    row_gains = ("k_cpa",)
    conflict_keeps: Literal["velocity", "target"] = "velocity"
    hysteresis = (("m_on", "m_off"),)
    bounds = MappingProxyType(
        {
            b.name: b
            for b in (
                Bound(
                    "k_cpa",
                    2.0,
                    200.0,
                    "linear",
                    "m^0.5 m/s",
                    "CPA gain (relative to k: the CPA/separation ratio); widened from 80, where a run ended",
                ),
                Bound("m_on", 0.0, 5.0, "linear", "m", "CPA switch-on margin over d0"),
                Bound(
                    "m_off",
                    0.0,
                    20.0,
                    "linear",
                    "m",
                    "CPA latched margin over d0 (decoded as max(m_off, m_on)); widened from 10, where a run ended",  # noqa: E501
                ),
                Bound("sin_min", 0.1, 0.9, "linear", "-", "encounter-class threshold: 6°..64°"),
                Bound("overtake_miss_min", 0.1, 5.0, "linear", "m", "overtaking tie-break threshold"),
            )
        }
    )

    def gains(self, q: PaperParams, p: Params) -> dict[str, float]:
        return {"k_cpa": p.k if q.k_cpa is None else q.k_cpa}

    def decide(self, enc: Encounter, q: PaperParams, p: Params) -> Avoidance:
        in_o, threats = no_threats(enc)
        other = enc.other
        if not len(other):
            return Avoidance(latched=in_o, threats=threats)
        cpa = closest_approach(enc)
        rel_o, miss = cpa.rel, cpa.miss
        thr = p.d0 + np.where(enc.latched[other], q.m_off, q.m_on)
        threat = cpa.moving & (cpa.tau > 0.0) & (cpa.tau <= p.tau_h) & (norm(miss) < thr)
        t = threat.nonzero()[0]
        in_o[other[t]] = True
        net = other[~threat & (enc.r[other] < p.d0)]
        if not len(t):
            return Avoidance(latched=in_o, threats=threats, net=net)
        ti, tj = enc.pair_i[other[t]], enc.pair_j[other[t]]
        vel = enc.vel
        vi, vj = vel.take(ti, axis=1), vel.take(tj, axis=1)
        rel_t, r_t = rel_o.take(t, axis=1), enc.r[other[t]]
        e_dir = cpa_direction(rel_t, vi, vj, miss.take(t, axis=1), enc.swarm[ti], enc.swarm[tj], q)
        k_cpa = self.gains(q, p)["k_cpa"] if enc.gains is None else enc.gains["k_cpa"].take(ti)
        magnitude = k_cpa * psi(r_t, p.D_safe2, p.r_min)
        if q.magnitude == "eq32_literal":
            h = cross(vi, vj)
            hn = norm(h)
            sin_a = hn / np.maximum(norm(vi) * norm(vj), EPS)
            d_line = np.abs(dot(h, rel_t)) / np.maximum(hn, EPS)
            magnitude = magnitude * sin_a * d_line / np.maximum(r_t, p.r_min)
        f_cpa, n_threats = mean_per_focal(ti, magnitude * e_dir, enc.n)
        return Avoidance(
            latched=in_o,
            threats=n_threats[enc.focal],
            force=f_cpa.take(enc.focal, axis=1),
            net=net,
        )


def cpa_direction(rel: F64, vi: F64, vj: F64, miss: F64, si: I64, sj: I64, q: PaperParams) -> F64:
    """Avoidance direction ê_ij of eq 32 with the corrected sign and the §3.3 fallbacks, (3, K).

    The head-on and overtaking fallbacks are evaluated only if some pair needs them.
    """
    h = cross(vi, vj)
    hn = norm(h)
    side = np.where(dot(h, rel) >= 0.0, -1.0, 1.0)
    crossing_dir = side * (h / np.where(hn > 0, hn, 1.0))
    if q.direction == "h_only":
        return crossing_dir
    vi_n = norm(vi)
    speeds = vi_n * norm(vj)
    sin_a = np.where(speeds > 0, hn / np.where(speeds > 0, speeds, 1.0), 0.0)
    crossing = sin_a >= q.sin_min
    if np.count_nonzero(crossing) == crossing.size:
        return crossing_dir
    head_on = ~crossing & (dot(vi, vj) < 0.0)
    right = starboard_of(vi, vi_n)
    fallback = right
    if np.count_nonzero(~crossing & ~head_on):  # overtaking
        vi_hat = unit(vi, vi_n)
        m_perp = miss - dot(miss, vi_hat) * vi_hat
        m_perp_n = norm(m_perp)
        tie = np.where(si < sj, 1.0, -1.0) * right
        overtake_dir = np.where(m_perp_n > q.overtake_miss_min, -unit(m_perp, m_perp_n), tie)
        fallback = np.where(head_on, right, overtake_dir)
    return np.where(crossing, crossing_dir, fallback)


RULE = PaperRule()
