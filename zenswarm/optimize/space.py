"""The search space: optimised parameter names, bounds and the [0, 1] encoding (docs/spec/model.md §4.3).

Weights are log-encoded, x = (log10 w + 3)/6, so x ∈ [0, 1] ⇔ w ∈ [1e-3, 1e3]. Every other parameter
is linear in its documented bounds, x = (v − lo)/(hi − lo). CMA-ES works in x; a point outside
[0, 1] is evaluated at the clipped point (the sampled x itself is what CMA-ES is told about).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from zenswarm.bounds import Bound
from zenswarm.params import Params

F64 = NDArray[np.float64]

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
        Bound("D_safe1", 30.0, 150.0, "linear", "m", "flocking-neighbour range"),
    )
}
"""Search bounds of the model's parameters; an avoidance rule declares its own (`AvoidanceRule.bounds`)."""

WEIGHTS: tuple[str, ...] = ("w1", "w2", "w3", "w4")
RELATIVE: tuple[str, ...] = ("w1", "w2", "w3")
"""w1..w3 with w4 held at its base value: v_des = Σ w f is scale-invariant for fixed-wing UAVs
(docs/spec/model.md §2.6, §4.4), so optimising all four leaves a flat ray along which CMA-ES drifts to the
bounds (a run ended with w1 = w4 = 1000, both on the upper bound)."""
AVOIDANCE: tuple[str, ...] = ("k_cpa", "d_sep", "D_safe2", "tau_h", "m_on", "m_off", "sin_min")
DEFAULT_NAMES: tuple[str, ...] = RELATIVE + AVOIDANCE
"""Default `--optimize` set: w1..w3 relative to a fixed w4, and the avoidance parameters
(k is redundant with w1). k_cpa, m_on, m_off and sin_min are the paper rule's (the rule the
optimiser tunes unless told otherwise)."""


def bounds_for(p: Params) -> dict[str, Bound]:
    """Every parameter `p` lets `optimize` tune: the model's and its avoidance rule's."""
    return {**BOUNDS, **p.rule.bounds}


def param_value(p: Params, name: str) -> float:
    """The value of parameter `name` in `p`: a model key, or one of its avoidance rule's (whose
    per-row gains report their effective value, e.g. k_cpa = k when unset)."""
    if name in BOUNDS:
        return float(getattr(p, name))
    effective = p.rule.gains(p.avoidance, p)
    return float(effective[name] if name in effective else getattr(p.avoidance, name))


def parse_names(text: str, base: Params | None = None) -> tuple[str, ...]:
    """`"w1,w2,D_safe2"` → names; `weights` and `avoidance` expand; raises ValueError on names that
    neither the model nor the avoidance rule of `base` (default: the paper's method) can tune."""
    known = bounds_for(base if base is not None else Params(avoidance="paper"))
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
            if name not in known:
                raise ValueError(f"cannot optimise {name!r}; choose from {', '.join(known)}")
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

    def __post_init__(self) -> None:
        known = bounds_for(self.base)
        unknown = [n for n in self.names if n not in known]
        if unknown:
            raise ValueError(
                f"cannot optimise {', '.join(unknown)} with the avoidance rule {self.base.avoidance.rule!r}; "
                f"choose from {', '.join(known)}"
            )

    @property
    def dim(self) -> int:
        return len(self.names)

    def decode(self, x: Sequence[float] | F64) -> dict[str, float]:
        """Natural values of x (clipped to [0, 1] first); the off side of each of the rule's
        hysteresis pairs raised to at least its on side (m_off ≥ m_on)."""
        xc = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        bounds = bounds_for(self.base)
        out: dict[str, float] = {}
        for name, xi in zip(self.names, xc, strict=True):
            b = bounds[name]
            if b.scale == "log":
                out[name] = 10.0 ** (math.log10(b.lo) + float(xi) * (math.log10(b.hi) - math.log10(b.lo)))
            else:
                out[name] = b.lo + float(xi) * (b.hi - b.lo)
        for on, off in self.base.rule.hysteresis:
            on_value = out.get(on, param_value(self.base, on))
            if off in out:
                out[off] = max(out[off], on_value)
            elif on_value > param_value(self.base, off):
                out[off] = on_value
        return out

    def encode(self, values: dict[str, Any]) -> F64:
        """x of natural values (missing names: from `base`), clipped to [0, 1]."""
        bounds = bounds_for(self.base)
        xs = []
        for name in self.names:
            b = bounds[name]
            v = float(values.get(name, param_value(self.base, name)))
            if b.scale == "log":
                x = (math.log10(max(v, 1e-300)) - math.log10(b.lo)) / (math.log10(b.hi) - math.log10(b.lo))
            else:
                x = (v - b.lo) / (b.hi - b.lo)
            xs.append(min(1.0, max(0.0, x)))
        return np.array(xs, dtype=np.float64)

    def params(self, x: Sequence[float] | F64) -> Params:
        """The full parameter set evaluated for x."""
        return self.base.with_overrides(self.overrides(self.decode(x)), source="optimizer")

    def overrides(self, values: dict[str, float]) -> dict[str, Any]:
        """`values` as a parameter table: model keys flat, the rule's in the `avoidance` table."""
        table: dict[str, Any] = {k: v for k, v in values.items() if k in BOUNDS}
        rule = {k: v for k, v in values.items() if k not in BOUNDS}
        if rule:
            table["avoidance"] = rule
        return table
