"""The C step of the benchmark (benchmarks/c/step.c) flies the NumPy engine's step: same positions and
velocities to 1e-12 and the same CPA latches over 20 steps of a fleet with inter-swarm threats.
Skipped without a C compiler."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from benchmarks import cstep
from benchmarks.engine import warmed_engine


@pytest.mark.parametrize("n", [10, 30])
def test_the_c_step_agrees_with_the_numpy_step(n: int) -> None:
    if not cstep.available():
        pytest.skip(f"the C step cannot be built: {cstep.why_not}")
    engine = warmed_engine(n, path="numpy")
    c = cstep.CStep(engine)
    ref = copy.deepcopy(engine)
    steps = 20
    latches = 0
    for _ in range(steps):
        ref.step()
        latches += len(ref.latch_keys)
    assert c.run(steps) == steps
    assert latches > 0  # the CPA rule was exercised
    np.testing.assert_allclose(c.pos, ref.pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.vel, ref.vel, rtol=0, atol=1e-12)
    assert np.array_equal(c.latch_keys, np.sort(ref.latch_keys))
    assert np.array_equal(c.active_ids, np.flatnonzero(ref.active))
