"""The search space: optimised parameter names, bounds and the [0, 1] encoding (model.md §4.3).

Weights are log-encoded, x = (log10 w + 3)/6, so x ∈ [0, 1] ⇔ w ∈ [1e-3, 1e3]. Every other parameter
is linear in its documented bounds, x = (v − lo)/(hi − lo). CMA-ES works in x; a point outside
[0, 1] is evaluated at the clipped point (the sampled x itself is what CMA-ES is told about).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from zenswarm.params import Params

F64 = NDArray[np.float64]
Scale = Literal["log", "linear"]


@dataclass(frozen=True, slots=True)
class Bound:
    """Range of one optimised parameter in natural units; `unit` is for tables and plots."""

    name: str
    lo: float
    hi: float
    scale: Scale
    unit: str
    why: str


BOUNDS: dict[str, Bound] = {
    b.name: b
    for b in (
        Bound("w1", 1e-3, 1e3, "log", "-", "separation/CPA weight (§2.6)"),
        Bound("w2", 1e-3, 1e3, "log", "-", "alignment weight"),
        Bound("w3", 1e-3, 1e3, "log", "1/s", "cohesion weight"),
        Bound("w4", 1e-3, 1e3, "log", "-", "target weight"),
        Bound(
            "k", 2.0, 80.0, "linear", "m^0.5 m/s", "repulsion gain; f_sep ∝ w1·k, so k is redundant with w1"
        ),
        Bound(
            "k_cpa",
            2.0,
            200.0,
            "linear",
            "m^0.5 m/s",
            "CPA gain (relative to k: the CPA/separation ratio); widened from 80, where a run ended",
        ),
        Bound("d_sep", 15.0, 50.0, "linear", "m", "intra-swarm repulsion range, at least d0"),
        Bound(
            "D_safe2",
            50.0,
            300.0,
            "linear",
            "m",
            "inter-swarm range; 10-60 s before contact at 5-10 m/s (300 m: a plausible radio range)",
        ),
        Bound(
            "tau_h",
            5.0,
            60.0,
            "linear",
            "s",
            "CPA look-ahead; 60 s ≥ D_safe2/closing speed at ≥ 5 m/s, i.e. no horizon limit",
        ),
        Bound("m_on", 0.0, 5.0, "linear", "m", "CPA switch-on margin over d0"),
        Bound(
            "m_off",
            0.0,
            20.0,
            "linear",
            "m",
            "CPA latched margin over d0 (decoded as max(m_off, m_on)); widened from 10, where a run ended",
        ),
        Bound("sin_min", 0.1, 0.9, "linear", "-", "encounter-class threshold: 6°..64°"),
        Bound("overtake_miss_min", 0.1, 5.0, "linear", "m", "overtaking tie-break threshold"),
        Bound("D_safe1", 30.0, 150.0, "linear", "m", "flocking-neighbour range"),
    )
}

WEIGHTS: tuple[str, ...] = ("w1", "w2", "w3", "w4")
RELATIVE: tuple[str, ...] = ("w1", "w2", "w3")
"""w1..w3 with w4 held at its base value: v_des = Σ w f is scale-invariant for fixed-wing UAVs
(model.md §2.6, §4.4), so optimising all four leaves a flat ray along which CMA-ES drifts to the
bounds (a run ended with w1 = w4 = 1000, both on the upper bound)."""
AVOIDANCE: tuple[str, ...] = ("k_cpa", "d_sep", "D_safe2", "tau_h", "m_on", "m_off", "sin_min")
DEFAULT_NAMES: tuple[str, ...] = RELATIVE + AVOIDANCE
"""Default `--optimize` set: w1..w3 relative to a fixed w4, and the avoidance parameters
(k is redundant with w1)."""


def parse_names(text: str) -> tuple[str, ...]:
    """`"w1,w2,D_safe2"` → names; `weights` and `avoidance` expand; raises ValueError on unknown names."""
    out: list[str] = []
    for tok in (t.strip() for t in text.split(",")):
        if not tok:
            continue
        group = {
            "weights": WEIGHTS,
            "relative": RELATIVE,
            "avoidance": AVOIDANCE,
            "default": DEFAULT_NAMES,
        }.get(tok)
        for name in group or (tok,):
            if name not in BOUNDS:
                raise ValueError(f"cannot optimise {name!r}; choose from {', '.join(BOUNDS)}")
            if name not in out:
                out.append(name)
    if not out:
        raise ValueError("no parameter to optimise")
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Space:
    """An ordered set of optimised parameters over a base `Params` (the fixed values)."""

    names: tuple[str, ...]
    base: Params

    @property
    def dim(self) -> int:
        return len(self.names)

    def decode(self, x: Sequence[float] | F64) -> dict[str, float]:
        """Natural values of x (clipped to [0, 1] first), m_off raised to at least m_on."""
        xc = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        out: dict[str, float] = {}
        for name, xi in zip(self.names, xc, strict=True):
            b = BOUNDS[name]
            if b.scale == "log":
                out[name] = 10.0 ** (math.log10(b.lo) + float(xi) * (math.log10(b.hi) - math.log10(b.lo)))
            else:
                out[name] = b.lo + float(xi) * (b.hi - b.lo)
        m_on = out.get("m_on", self.base.m_on)
        if "m_off" in out:
            out["m_off"] = max(out["m_off"], m_on)
        elif m_on > self.base.m_off:
            out["m_off"] = m_on
        return out

    def encode(self, values: dict[str, Any]) -> F64:
        """x of natural values (missing names: from `base`), clipped to [0, 1]."""
        xs = []
        for name in self.names:
            b = BOUNDS[name]
            v = float(values.get(name, _base_value(self.base, name)))
            if b.scale == "log":
                x = (math.log10(max(v, 1e-300)) - math.log10(b.lo)) / (math.log10(b.hi) - math.log10(b.lo))
            else:
                x = (v - b.lo) / (b.hi - b.lo)
            xs.append(min(1.0, max(0.0, x)))
        return np.array(xs, dtype=np.float64)

    def params(self, x: Sequence[float] | F64) -> Params:
        """The full parameter set evaluated for x."""
        return self.base.with_overrides(self.decode(x), source="optimizer")


def _base_value(p: Params, name: str) -> float:
    return p.k_cpa_effective if name == "k_cpa" else float(getattr(p, name))
