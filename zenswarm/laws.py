"""The distance laws of the flight model: repulsion ψ (docs/spec/model.md eq 6) and the braking curve (eq 8).

Distances in m, speeds in m/s; elementwise over arrays.
"""

from __future__ import annotations

import math

import numpy as np

from zenswarm.vectors import F64


def psi(r: F64, reach: float, r_min: float) -> F64:
    """Repulsion law ψ(r; R) = 1/√max(r, r_min) − 1/√R for r ≤ R, else 0 (eq 6)."""
    return np.where(r <= reach, 1.0 / np.sqrt(np.maximum(r, r_min)) - 1.0 / math.sqrt(reach), 0.0)


def braking_curve(r: F64, a: float, p: float) -> F64:
    """V18's braking curve D(r, a, p) (eq 8, '0 < rp' fixed): the speed that can be stopped in r."""
    rp = r * p
    out = np.where(rp < a / p, rp, np.sqrt(np.maximum(2.0 * a * r - a * a / (p * p), 0.0)))
    return np.where(r <= 0.0, 0.0, out)
