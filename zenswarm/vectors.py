"""Vector arithmetic of the flight model on component-major arrays, IEEE-exact and order-fixed.

Vectors are stored (3, K): row c is component c of K vectors, so rows are contiguous and per-vector
scalars (K,) broadcast without reshaping. Every helper uses + − × ÷ √ only and sums components
left to right; per-focal sums go through one `np.bincount`, which adds each bin's terms one by one
in pair order. That is what keeps the engine and a UAV process bit-equal (`zenswarm.model`).
Units are whatever the inputs carry (m, m/s).
"""

from __future__ import annotations

import functools
from typing import Final, cast

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]

EPS: Final = 1e-9
"""Below this norm a vector counts as zero (docs/spec/model.md §0)."""

_NEXT: Final = np.array([1, 2, 0])
_PREV: Final = np.array([2, 0, 1])
_DOWN_Y: Final = np.array([[0.0], [-1.0], [0.0]])


def norm(x: F64) -> F64:
    """|x| of the columns of a (3, K) array, summed x² + y² + z² left to right."""
    sq = x * x
    return cast(F64, np.sqrt(sq[0] + sq[1] + sq[2]))


def dot(a: F64, b: F64) -> F64:
    """Column-wise a·b of (3, K) arrays, summed left to right."""
    ab = a * b
    return cast(F64, ab[0] + ab[1] + ab[2])


def cross(a: F64, b: F64) -> F64:
    """Columns a × b; row c is a[c+1]·b[c+2] − a[c+2]·b[c+1] (indices mod 3)."""
    return a.take(_NEXT, axis=0) * b.take(_PREV, axis=0) - a.take(_PREV, axis=0) * b.take(_NEXT, axis=0)


def unit(x: F64, n: F64 | None = None) -> F64:
    """Columns x/|x|, the zero vector where |x| < 1e-9 (docs/spec/model.md §0); `n` is |x| if known."""
    if n is None:
        n = norm(x)
    small = n < EPS
    if not np.count_nonzero(small):  # (`ndarray.any` goes through a Python wrapper: slower)
        return x / n
    return np.where(small, 0.0, x / np.where(small, 1.0, n))


def starboard_of(v: F64, v_n: F64 | None = None) -> F64:
    """Horizontal right-hand side unit(v × e_z) of (3, K) velocities; `v_n` is |v| if known.

    For (near-)vertical flight docs/spec/model.md §0 fixes (0, −1, 0); the code flips it for descents,
    (0, 1, 0), so that starboard(−v) = −starboard(v) holds there too and a vertical head-on pair
    still separates (docs/spec/model.md §0, note).
    """
    side = np.zeros_like(v)  # (v_y, −v_x, 0)
    side[0] = v[1]
    np.negative(v[0], out=side[1])
    side_n = norm(side)
    vertical = side_n < 1e-6 * (norm(v) if v_n is None else v_n)
    if not np.count_nonzero(vertical):
        return unit(side, side_n)
    return np.where(vertical, _DOWN_Y * np.where(v[2] < 0.0, -1.0, 1.0), unit(side, side_n))


def starboard(v: F64) -> F64:
    """`starboard_of` for (M, 3) row vectors."""
    return np.ascontiguousarray(starboard_of(np.asarray(v, dtype=np.float64).T).T)


def sum_per_focal(idx: I64, values: F64, n: int) -> F64:
    """Per-focal sums (q, n) of the columns of `values` (q, K), column k going to focal idx[k].

    One `np.bincount` over keys c·n + idx: each bin still adds its terms one by one in pair order.
    """
    q = len(values)
    keys = (idx + _row_offsets(q, n)).ravel()
    sums = np.bincount(keys, weights=values.ravel(), minlength=q * n)
    return cast(F64, sums).reshape(q, n)


@functools.lru_cache(maxsize=256)
def _row_offsets(q: int, n: int) -> I64:
    """The bin offsets c·n (q, 1) of `sum_per_focal`, cached (read-only)."""
    out = n * np.arange(q, dtype=np.int64)[:, None]
    out.flags.writeable = False
    return out


def mean_per_focal(idx: I64, values: F64, n: int) -> tuple[F64, I64]:
    """Per-focal means (q, n) of the columns of `values` (0 where none) and the counts (n,)."""
    count = np.bincount(idx, minlength=n)
    return sum_per_focal(idx, values, n) / np.maximum(count, 1), count
