"""Transfer functions, order parameters and fitness (docs/spec/model.md §4) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.helpers import PAPER
from zenswarm.analysis.fitness import (
    F1,
    F2,
    S,
    Theta,
    batch_fitness,
    batch_order_parameters,
    fitness,
    fitness_value,
    order_parameters,
    per_sample_order_parameters,
)
from zenswarm.analysis.separation import safety
from zenswarm.engine import simulate
from zenswarm.params import Params
from zenswarm.scenario import load_scenario

NAN3 = [math.nan] * 3


def hand_run() -> tuple[np.ndarray, np.ndarray, list[str]]:
    """3 UAVs (A, A, B), 3 samples; UAV3 absent at sample 1, only UAV3 present at sample 2."""
    pos = np.array(
        [
            [[0, 0, 0], [10, 0, 0], [0, 20, 0]],  # d12 = 10 (< 15), d13 = 20, d23 = 22.4
            [[0, 0, 0], [15, 0, 0], NAN3],  # d12 = 15 exactly: Θ(0) = 1/2
            [NAN3, NAN3, [0, 0, 0]],  # one UAV: counts for ξ_vel only
        ],
        dtype=float,
    )
    vel = np.array(
        [
            [[5, 0, 0], [0, 5, 0], [3, 4, 0]],  # same-label cosine 0; speeds 5, 5, 5
            [[2, 0, 0], [4, 3, 0], NAN3],  # cosine 0.8; speeds 2, 5
            [NAN3, NAN3, [0, 0, 1]],  # speed 1
        ],
        dtype=float,
    )
    return pos, vel, ["A", "A", "B"]


def test_theta_is_the_half_maximum_step():
    assert Theta(-1e-12) == 0.0
    assert Theta(0.0) == 0.5
    assert Theta(3.0) == 1.0
    np.testing.assert_array_equal(Theta(np.array([-2.0, 0.0, 2.0])), [0.0, 0.5, 1.0])


def test_s_is_continuous_at_both_ends_and_half_in_the_middle():
    x0, d = 5.0, 1.5
    assert S(x0 - d, x0, d) == 1.0
    assert S(x0, x0, d) == 0.0
    assert S(x0 - d + 1e-9, x0, d) == pytest.approx(1.0, abs=1e-12)
    assert S(x0 - 1e-9, x0, d) == pytest.approx(0.0, abs=1e-12)
    assert S(x0 - d / 2, x0, d) == pytest.approx(0.5)
    assert S(-100.0, x0, d) == 1.0
    assert S(100.0, x0, d) == 0.0
    # quarter point: ½(1 − cos(−3π/4)) = ½(1 + √2/2)
    assert S(x0 - 0.75 * d, x0, d) == pytest.approx(0.5 * (1 + math.sqrt(0.5)))
    xs = np.linspace(0, 10, 1001)
    assert np.all(np.diff(S(xs, x0, d)) <= 0), "S must be non-increasing"


def test_f1_is_one_minus_s():
    xs = np.array([3.0, 3.5, 4.25, 5.0, 6.0])
    np.testing.assert_allclose(F1(xs, 5.0, 1.5), 1.0 - S(xs, 5.0, 1.5))
    assert F1(4.25, 5.0, 1.5) == pytest.approx(0.5)
    assert F1(5.0, 5.0, 1.5) == 1.0
    assert F1(3.5, 5.0, 1.5) == 0.0


def test_f2_sharp_peak():
    a = 1e-4
    assert F2(0.0, a) == 1.0
    assert F2(a, a) == pytest.approx(0.25)
    assert F2(3 * a, a) == pytest.approx(1 / 16)
    assert F2(1.0, 0.5) == pytest.approx(0.25 / 2.25)


def test_per_sample_order_parameters_by_hand():
    pos, vel, labels = hand_run()
    ps = per_sample_order_parameters(pos, vel, labels, d_col=15.0)
    np.testing.assert_allclose(ps.xi_col[:2], [2 / 6, 1 / 2])
    np.testing.assert_allclose(ps.xi_cor[:2], [0.0, 0.8], atol=1e-15)
    np.testing.assert_allclose(ps.xi_vel, [5.0, 3.5, 1.0])
    assert math.isnan(ps.xi_col[2])
    assert math.isnan(ps.xi_cor[2])


def test_order_parameters_by_hand():
    pos, vel, labels = hand_run()
    op = order_parameters(pos, vel, labels, d_col=15.0)
    assert op.xi_col == pytest.approx((1 / 3 + 1 / 2) / 2)
    assert op.xi_cor == pytest.approx(0.4)
    assert op.xi_vel == pytest.approx((5.0 + 3.5 + 1.0) / 3)


def test_order_parameters_constant_n_is_eq16_literally():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 30, size=(4, 5, 3))
    vel = rng.normal(size=(4, 5, 3))
    labels = ["A", "B", "A", "B", "B"]
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    off = ~np.eye(5, dtype=bool)
    expected_col = np.heaviside(15.0 - d, 0.5)[:, off].sum() / (4 * 5 * 4)
    u = vel / np.linalg.norm(vel, axis=-1, keepdims=True)
    cos = np.einsum("tik,tjk->tij", u, u)
    same = (np.array(labels)[:, None] == np.array(labels)[None, :]) & off
    expected_cor = cos[:, same].mean()
    op = order_parameters(pos, vel, labels, d_col=15.0)
    assert op.xi_col == pytest.approx(expected_col)
    assert op.xi_cor == pytest.approx(expected_cor)
    assert op.xi_vel == pytest.approx(np.linalg.norm(vel, axis=-1).mean())


def test_fitness_by_hand():
    pos, vel, labels = hand_run()
    p = Params()
    f = fitness(pos, vel, labels, p)
    xi_col = 5 / 12
    assert f.F_cor == pytest.approx(0.4)
    assert f.F_col == pytest.approx(1e-8 / (xi_col + 1e-4) ** 2)
    assert f.F_speed == pytest.approx(F1(9.5 / 3, 5.0, 1.5))
    assert pytest.approx(f.F_cor * f.F_col * f.F_speed) == f.F
    # a negative correlation gives F_cor = 0
    assert fitness_value(0.0, -0.3, 5.0, a_up=1e-4, v_flock=5.0, v_up=1.5) == 0.0
    assert fitness_value(0.0, 0.9, 5.0, a_up=1e-4, v_flock=5.0, v_up=1.5) == pytest.approx(0.9)


def test_batch_matches_single_runs_with_nan_padding():
    pos, vel, labels = hand_run()
    rng = np.random.default_rng(0)
    pos2 = rng.uniform(0, 40, size=pos.shape)
    vel2 = rng.normal(size=vel.shape)
    pos2[:, 2] = np.nan  # a 2-UAV run padded to N = 3
    vel2[:, 2] = np.nan
    batch_pos, batch_vel = np.stack([pos, pos2]), np.stack([vel, vel2])
    col, cor, spd = batch_order_parameters(batch_pos, batch_vel, labels, d_col=15.0)
    p = Params()
    for b, (pp, vv) in enumerate(((pos, vel), (pos2, vel2))):
        op = order_parameters(pp, vv, labels, d_col=15.0)
        assert (col[b], cor[b], spd[b]) == pytest.approx((op.xi_col, op.xi_cor, op.xi_vel))
        assert batch_fitness(batch_pos, batch_vel, labels, p)[b] == pytest.approx(
            fitness(pp, vv, labels, p).F
        )


def test_safety_counts_inter_swarm_pair_steps_below_d0():
    pos = np.array(
        [
            [[0, 0, 0], [5, 0, 0], [0, 10, 0]],  # intra 5 m (ignored); inter 10 m and 11.18 m
            [[0, 0, 0], [5, 0, 0], [0, 15, 0]],  # exactly d0: not a violation; other 15.8 m
            [[0, 0, 0], [5, 0, 0], NAN3],
        ],
        dtype=float,
    )
    labels = ["A", "A", "B"]
    s = safety(pos, labels, 15.0)
    assert s.violations == 2
    assert s.min_distance == pytest.approx(10.0)
    assert s.penalty == pytest.approx((15 - 10) / 15 + (15 - math.hypot(5, 10)) / 15)
    assert safety(pos, ["A", "A", "A"], 15.0).violations == 0


def test_fitness_is_invariant_to_scaling_the_published_weights():
    """F(0.01·w_pub) = F(w_pub) on paper-1 (docs/spec/model.md §2.6, §4.4)."""
    scenario = load_scenario(PAPER[0])
    p = scenario.params
    scaled = p.with_overrides({k: 0.01 * getattr(p, k) for k in ("w1", "w2", "w3", "w4")}, source="test")
    results = []
    for params in (p, scaled):
        tr = simulate(scenario.with_params(params))
        results.append(fitness(tr.position, tr.velocity, tr.swarm, params).F)
    assert 0.99 < results[0] <= 1.0
    assert results[1] == pytest.approx(results[0], abs=1e-9)
