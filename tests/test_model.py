"""Formula-level tests of the pure model: the traps docs/spec/model.md names, on hand-built fleets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from zenswarm.constraints import constrain
from zenswarm.laws import braking_curve, psi
from zenswarm.model import Fleet, Gains, canonical_order, combine, decide, dense_pairs, forces
from zenswarm.params import Params
from zenswarm.vectors import starboard


def fleet(pos, vel, swarm, goal=None, fixed_wing=True) -> Fleet:
    pos = np.asarray(pos, dtype=float)
    n = len(pos)
    return Fleet(
        pos=pos,
        vel=np.asarray(vel, dtype=float),
        swarm=np.asarray(swarm, dtype=np.int64),
        goal=np.asarray(pos + 1000.0 * np.asarray(vel, dtype=float) if goal is None else goal, dtype=float),
        fixed_wing=np.full(n, fixed_wing),
    )


def step(f: Fleet, p: Params, latched=None):
    n = len(f.pos)
    focal = np.arange(n, dtype=np.int64)
    pi, pj = dense_pairs(n, focal)
    lat = np.zeros(len(pi), dtype=bool) if latched is None else latched
    return decide(f, focal, pi, pj, lat, p)


# A quadrotor with the envelope opened up: the new velocity is v_des capped at v0, so its
# direction shows the direction of the force that was switched on.
FREE = {"a_max": 1e6, "theta_max": 3.14, "pitch_max": math.pi / 2 - 1e-9, "pitch_min": -math.pi / 2 + 1e-9}


def only(**weights: float) -> Params:
    base = {"w1": 0.0, "w2": 0.0, "w3": 0.0, "w4": 0.0, "avoidance": "paper"}
    return Params().with_overrides({**FREE, **base, **weights}, source="test")


def unit(v):
    return np.asarray(v) / np.linalg.norm(v)


@pytest.mark.parametrize("mode", ["friction", "plain"])
def test_alignment_pulls_toward_the_neighbours_velocity(mode):
    # same swarm, 30 m apart (outside d_sep, inside D_safe1, at r0_tor so the braking curve allows
    # no velocity difference), perpendicular velocities
    f = fleet([[0, 0, 0], [30, 0, 0]], [[5, 0, 0], [0, 5, 0]], [0, 0], fixed_wing=False)
    p = only(w2=1.0).with_overrides({"alignment_mode": mode, "v_tor": 0.0}, source="test")
    d = step(f, p)
    toward = unit(f.vel[1] - f.vel[0])
    assert np.dot(unit(d.vel[0]), toward) == pytest.approx(1.0, abs=1e-12)
    assert np.dot(unit(d.vel[1]), -toward) == pytest.approx(1.0, abs=1e-12)


def test_repulsion_pushes_apart_and_counts_only_interacting_neighbours():
    # i has one neighbour at 10 m and one at 60 m (outside d_sep): the mean is over one, not two
    f = fleet([[0, 0, 0], [10, 0, 0], [-60, 0, 0]], [[0, 5, 0]] * 3, [0, 0, 0], fixed_wing=False)
    d = step(f, only(w1=1.0))
    assert unit(d.vel[0]) == pytest.approx([-1.0, 0.0, 0.0])
    expected = 20.0 * (1 / math.sqrt(10) - 1 / math.sqrt(25))  # k ψ(10; 25) over ONE neighbour
    assert expected < 5.0  # below the speed cap, so the magnitude shows through
    assert np.linalg.norm(d.vel[0]) == pytest.approx(expected, rel=1e-12)


def test_cohesion_points_to_the_local_centroid():
    f = fleet([[0, 0, 0], [40, 0, 0], [0, 40, 0]], [[5, 0, 0]] * 3, [0, 0, 0], fixed_wing=False)
    d = step(f, only(w3=1.0))
    assert unit(d.vel[0]) == pytest.approx(unit([20.0, 20.0, 0.0]))


def test_braking_curve_matches_v18_branches():
    a, p = 4.0, 3.2
    r = np.array([-1.0, 0.0, 0.2, a / p**2, 10.0])
    got = braking_curve(r, a, p)
    assert got[0] == 0.0 and got[1] == 0.0
    assert got[2] == pytest.approx(0.2 * p)
    assert got[3] == pytest.approx(a / p)  # both branches meet at r·p = a/p
    assert got[4] == pytest.approx(math.sqrt(2 * a * 10.0 - a**2 / p**2))


def test_psi_is_zero_at_and_beyond_its_range_and_floored_near_zero():
    r = np.array([0.0, 0.1, 25.0, 30.0])
    got = psi(r, 25.0, 0.1)
    assert got[0] == got[1] == pytest.approx(1 / math.sqrt(0.1) - 1 / 5)
    assert got[2] == pytest.approx(0.0, abs=1e-15)
    assert got[3] == 0.0


def _cpa_pair_directions(pos, vel, swarm):
    """The new velocities of a two-UAV, two-swarm encounter when only the CPA force acts."""
    f = fleet(pos, vel, swarm, fixed_wing=False)
    d = step(f, only(w1=1.0))
    assert d.threats.tolist() == [1, 1]
    return unit(d.vel[0]), unit(d.vel[1])


def test_cpa_direction_is_antisymmetric_when_crossing():
    # perpendicular crossing, j 4 m higher: i must go down, j up (−ĥ / +ĥ)
    e_i, e_j = _cpa_pair_directions([[0, 0, 0], [100, -100, 4]], [[5, 0, 0], [0, 5, 0]], [0, 1])
    assert e_i == pytest.approx(-e_j, abs=1e-8)
    assert e_i[2] < -0.99


def test_cpa_crossing_tie_at_equal_altitude_breaks_deterministically():
    # h·p = 0 exactly: i takes −ĥ, j takes +ĥ (test T2 of the spec)
    e_i, e_j = _cpa_pair_directions([[0, 0, 0], [100, -100, 0]], [[5, 0, 0], [0, 5, 0]], [0, 1])
    assert e_i == pytest.approx(-e_j, abs=1e-8)
    assert abs(e_i[2]) == pytest.approx(1.0)


def test_cpa_head_on_on_one_line_turns_both_to_starboard():
    # exact head-on, h = 0: the paper's eq 32 is 0/0 here; both turn right, antisymmetric
    e_i, e_j = _cpa_pair_directions([[0, 0, 0], [100, 0, 0]], [[5, 0, 0], [-5, 0, 0]], [0, 1])
    assert e_i == pytest.approx([0.0, -1.0, 0.0])
    assert e_j == pytest.approx([0.0, 1.0, 0.0])


def test_cpa_overtaking_on_one_line_uses_the_label_tie_break():
    # j catches up with i from behind on the same line: miss vector 0, labels decide
    e_i, e_j = _cpa_pair_directions([[0, 0, 0], [-30, 0, 0]], [[2, 0, 0], [5, 0, 0]], [0, 1])
    assert e_i == pytest.approx(-e_j, abs=1e-12)
    assert e_i == pytest.approx(starboard(np.array([[2.0, 0, 0]]))[0])


def _direction(azimuth: float, z: float) -> np.ndarray:
    """The unit vector at `azimuth` [rad] and height `z` in [-1, 1] (uniform on the sphere)."""
    r = math.sqrt(max(0.0, 1.0 - z * z))
    return np.array([r * math.cos(azimuth), r * math.sin(azimuth), z])


def _across(e: np.ndarray, angle: float) -> np.ndarray:
    """The unit vector perpendicular to the unit vector `e`, at `angle` [rad] around it."""
    a = unit(np.cross(e, np.eye(3)[np.argmin(np.abs(e))]))
    return math.cos(angle) * a + math.sin(angle) * np.cross(e, a)


@st.composite
def crossing_conflicts(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rel, vi, vj): j at `rel` from i, crossing i's track on a CPA collision course by construction.

    Velocities first: speeds 0.5..5 m/s, at an angle α with sin α >= sin_min (a crossing, not the
    §3.3 head-on/overtaking fallbacks). Then the CPA: a miss vector perpendicular to the closing
    velocity v = vj − vi, shorter than the threat threshold d0 + m_on, reached after τ <= τ_h; the
    start is back-propagated from it, rel = miss − v τ, 16 m or more apart and inside D_safe2.
    """
    p = Params(avoidance="paper")
    q = p.avoidance
    f = st.floats
    speed_i, speed_j = draw(f(0.5, 5)), draw(f(0.5, 5))
    e_i = _direction(draw(f(0, 2 * math.pi)), draw(f(-1, 1)))
    lo = math.asin(q.sin_min) + 1e-3
    alpha = draw(f(lo, math.pi - lo))
    e_j = math.cos(alpha) * e_i + math.sin(alpha) * _across(e_i, draw(f(0, 2 * math.pi)))
    vi, vj = speed_i * e_i, speed_j * e_j
    v = vj - vi
    closing = float(np.linalg.norm(v))
    assume(closing >= 0.6)  # (slower, no start 16 m or more away reaches its CPA within τ_h)
    miss = draw(f(0, 0.97 * (p.d0 + q.m_on))) * _across(v / closing, draw(f(0, 2 * math.pi)))
    near, far = 16.0, min(0.93 * p.D_safe2, 0.99 * p.tau_h * closing)  # distance along the track
    tau = (near + draw(f(0, 1)) * (far - near)) / closing
    return miss - v * tau, vi, vj


@settings(max_examples=200, deadline=None)
@given(crossing_conflicts())
def test_cpa_pushes_always_separate_a_crossing_pair(conflict):
    rel, vi, vj = conflict
    f = fleet([[0, 0, 0], rel], [vi, vj], [0, 1], fixed_wing=False)
    d = step(f, only(w1=1.0))
    assert d.threats.tolist() == [1, 1]  # a conflict by construction
    assert np.dot(unit(d.vel[0]), unit(d.vel[1])) < -0.5  # opposite sides: the pair separates


@pytest.mark.xfail(
    reason="the §3.3 fallbacks take each UAV's own velocity (starboard, miss ⊥ own track), so they "
    "are antisymmetric only for exactly parallel flights; for nearly parallel ones (sin α < sin_min) "
    "both UAVs can be pushed the same way. Found by constructing conflicts for the property above.",
    strict=True,
)
@pytest.mark.parametrize(
    ("rel", "vi", "vj"),
    [
        ([-5.0, 0.0, 40.0], [0.0, 0.0, 4.0], [1.0, 0.0, -4.0]),  # near-vertical head-on: both to −y
        ([2.0, 0.0, 16.4], [3.873, 0.0, 1.0], [4.0, 0.0, 0.0]),  # overtaking at 14.5°: both climb
    ],
)
def test_cpa_pushes_separate_a_nearly_parallel_pair(rel, vi, vj):
    d = step(fleet([[0, 0, 0], rel], [vi, vj], [0, 1], fixed_wing=False), only(w1=1.0))
    assert d.threats.tolist() == [1, 1]
    assert np.dot(unit(d.vel[0]), unit(d.vel[1])) < -0.5


def test_starboard_of_a_vertical_flight_flips_with_its_direction():
    # Spec fix: docs/spec/model.md §0 gives every vertical velocity the same starboard (0, −1, 0), so two
    # quadrotors meeting head-on on a vertical line were both pushed to −y and never separated
    # (found by the property test above). Descending now gives (0, 1, 0): starboard(−v) = −starboard(v).
    up, down = starboard(np.array([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]]))
    assert up == pytest.approx([0.0, -1.0, 0.0])
    assert down == pytest.approx([0.0, 1.0, 0.0])
    e_i, e_j = _cpa_pair_directions([[0, 0, 0], [0, 0, -16]], [[0, 0, -1], [0, 0, 1]], [0, 1])
    assert e_i == pytest.approx(-e_j)


def test_head_on_and_parallel_flights_never_divide_by_zero():
    cases = [
        ([[0, 0, 0], [200, 0, 0]], [[5, 0, 0], [-5, 0, 0]]),  # head-on on one line
        ([[0, 0, 0], [0, 6, 0]], [[5, 0, 0], [5, 0, 0]]),  # parallel, equal speed: no CPA exists
        ([[0, 0, 0], [0, 0, 0.05]], [[5, 0, 0], [5, 0, 0]]),  # co-located within r_min
        ([[0, 0, 0], [30, 0, 0]], [[0, 0, 5], [0, 0, -5]]),  # vertical flight
    ]
    for fixed_wing in (True, False):
        for pos, vel in cases:
            with np.errstate(all="raise"):
                d = step(fleet(pos, vel, [0, 1], fixed_wing=fixed_wing), Params())
            assert np.isfinite(d.vel).all()


def test_fixed_wing_keeps_speed_and_turn_and_pitch_limits():
    rng = np.random.default_rng(1)
    p = Params()
    for _ in range(50):
        pos = rng.uniform(-100, 100, (8, 3))
        vel = valid_velocities(rng, 8, p)
        d = step(fleet(pos, vel, rng.integers(0, 3, 8)), p)
        assert np.linalg.norm(d.vel, axis=1) == pytest.approx(5.0, abs=1e-12)
        cos_turn = np.sum(unit_rows(d.vel) * unit_rows(vel), axis=1)
        assert (cos_turn >= math.cos(p.theta_max) - 1e-12).all()


def valid_velocities(rng, n, p: Params):
    """Speed v0, random heading, pitch inside the band (a valid state to start a step from)."""
    yaw = rng.uniform(-math.pi, math.pi, n)
    pitch = rng.uniform(p.pitch_min, p.pitch_max, n)
    return p.v0 * np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=1)


def unit_rows(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_quadrotor_respects_speed_cap_and_acceleration():
    rng = np.random.default_rng(2)
    p = Params()
    for _ in range(50):
        pos = rng.uniform(-60, 60, (6, 3))
        vel = valid_velocities(rng, 6, p) * rng.uniform(0.2, 1.0, (6, 1))
        d = step(fleet(pos, vel, rng.integers(0, 2, 6), fixed_wing=False), p)
        assert (np.linalg.norm(d.vel, axis=1) <= p.v0 + 1e-12).all()
        assert (np.linalg.norm(d.vel - vel, axis=1) <= p.a_max * p.dt + 1e-12).all()


def test_canonical_order_is_natural():
    ids = ["uav10", "uav2", "b1", "uav1", "a3"]
    assert [ids[n] for n in canonical_order(ids)] == ["a3", "b1", "uav1", "uav2", "uav10"]


def test_decision_does_not_mutate_its_inputs():
    f = fleet([[0, 0, 0], [20, 0, 0], [150, 5, 3]], [[5, 0, 0], [5, 0, 0], [-5, 0, 0]], [0, 0, 1])
    copies = [a.copy() for a in (f.pos, f.vel, f.swarm, f.goal)]
    step(f, Params())
    for before, after in zip(copies, (f.pos, f.vel, f.swarm, f.goal), strict=True):
        assert np.array_equal(before, after)


def test_per_uav_gains_equal_separate_runs_with_those_params():
    # two copies of one encounter in one batch, each flying its own weights and gains: every
    # row must be bit-equal to a decision with that row's Params (the optimiser's batching)
    base = fleet([[0, 0, 0], [20, 0, 0], [120, 3, 4]], [[5, 0, 0], [5, 0, 0], [-5, 0, 0]], [0, 0, 1])
    both = Fleet(
        pos=np.concatenate([base.pos, base.pos + 1e4]),
        vel=np.concatenate([base.vel, base.vel]),
        swarm=np.concatenate([base.swarm, base.swarm + 2]),
        goal=np.concatenate([base.goal, base.goal + 1e4]),
        fixed_wing=np.concatenate([base.fixed_wing, base.fixed_wing]),
    )
    paper = Params(avoidance="paper")
    other = {"w1": 300.0, "w3": 2.0, "k": 12.0, "avoidance": {"k_cpa": 30.0}}
    sets = [paper, paper.with_overrides(other, source="t")]
    gains = Gains(
        w=np.repeat([[q.w1, q.w2, q.w3, q.w4] for q in sets], 3, axis=0).T.copy(),
        k=np.repeat([q.k for q in sets], 3),
        rule={"k_cpa": np.repeat([q.rule.gains(q.avoidance, q)["k_cpa"] for q in sets], 3)},
    )
    focal = np.arange(6, dtype=np.int64)
    pi, pj = dense_pairs(6, focal)
    keep = (pi < 3) == (pj < 3)  # pairs only within each copy
    pi, pj = pi[keep], pj[keep]
    batched = decide(both, focal, pi, pj, np.zeros(len(pi), dtype=bool), sets[0], gains)
    for n, q in enumerate(sets):
        alone = step(base, q)
        assert np.array_equal(batched.vel[3 * n : 3 * n + 3], alone.vel)
        assert alone.threats.sum() > 0  # the CPA path was exercised


def test_forces_combine_and_constrain_compose_to_decide():
    f = fleet([[0, 0, 0], [20, 0, 0], [120, 3, 4]], [[5, 0, 0], [5, 0, 0], [-5, 0, 0]], [0, 0, 1])
    p = Params()
    focal = np.arange(3, dtype=np.int64)
    pi, pj = dense_pairs(3, focal)
    lat = np.zeros(len(pi), dtype=bool)
    terms = forces(f, focal, pi, pj, lat, p)
    v = constrain(f.vel, combine(f.vel, terms, p), f.fixed_wing, p)
    assert np.array_equal(v, decide(f, focal, pi, pj, lat, p).vel)
