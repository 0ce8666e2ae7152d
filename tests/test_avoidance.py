"""The turn-aware joint velocity selection rule (`avoidance = "vo"`, zenswarm.avoidance).

* unit tests of its pieces (acos proxy, candidate grid, closed-form turn-aware miss, latching,
  right-of-way);
* acceptance A1-A5/A7 of docs/spec/model.md §5.3 on the paper scenarios and T1-T6 flown with the rule;
* the battery regression in small form: fixed-seed encounters of `zenswarm battery --seed 0` that
  the paper rule fails and the new rule must pass (benchmarks/battery.py runs the full battery);
* stale states (docs/avoidance-study/stale-states.md): with fresh states the rule is bit-identical
  to the rule before ages existed; under delay, jitter, loss and noise it keeps d0 on the paper
  scenes, also at a delay where the rule without the allowance (k_age = k_noise = 0) does not.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from functools import cache

import msgspec
import numpy as np
import pytest

from tests.helpers import (
    PAPER,
    SCENARIOS,
    min_inter_swarm,
    min_intra_swarm,
    pitch_angles,
    turn_angles,
)
from zenswarm.avoidance.vo import acos_approx, candidate_grid, miss2, select
from zenswarm.battery import generate_encounter, scene_seed
from zenswarm.comm import CommParams
from zenswarm.engine import simulate
from zenswarm.model import Fleet, decide, dense_pairs, forces
from zenswarm.params import Params, ParamsError
from zenswarm.scenario import Scenario, load_scenario
from zenswarm.trajectory import Trajectory

VO = {"avoidance": "vo"}


Rule = str | tuple[tuple[str, object], ...]
"""A rule name, or a rule table as (key, value) pairs (hashable, for the caches)."""

MATE_OFF: Rule = (("rule", "vo"), ("k_mate", 0.0))
"""vo without its mate guard (the default before the guard)."""
OWN_AIM: Rule = (("rule", "vo"), ("aim", "own"), ("k_mate", 0.0))
"""vo with every member steering for the swarm's one end point and no mate guard (the rule before
`aim`)."""


def with_rule(sc: Scenario, rule: Rule) -> Scenario:
    table = rule if isinstance(rule, str) else dict(rule)
    return sc.with_params(sc.params.with_overrides({"avoidance": table}, source="test"))


@cache
def run(name: str, rule: Rule = "vo") -> Trajectory:
    return simulate(with_rule(load_scenario(SCENARIOS / f"{name}.toml"), rule))


# --- pieces -------------------------------------------------------------------------------------


def test_acos_proxy_is_within_7e_5_rad_and_monotone() -> None:
    c = np.linspace(-1.0, 1.0, 20001)
    a = acos_approx(c)
    assert np.max(np.abs(a - np.arccos(c))) < 7e-5
    assert np.all(np.diff(a) < 0)


def test_candidate_grid_is_unit_ordered_and_clipped_to_the_pitch_limits() -> None:
    a, b, g, delta, gamma = candidate_grid(math.radians(15), 8, 0.25, 2, -0.3, 0.3)
    assert len(a) == 17 * 5
    assert np.allclose(a * a + b * b + g * g, 1.0)
    assert delta[0] == 0.0 and gamma[0] == 0.0  # straight to the target first
    assert delta[5] < 0.0  # the first yaw offset after 0 is to starboard (ties go right)
    assert gamma.max() == pytest.approx(0.3) and gamma.min() == pytest.approx(-0.3)


def brute_miss(
    rel: np.ndarray, vi: np.ndarray, vj: np.ndarray, u: np.ndarray, turn: float, h: float
) -> float:
    t = np.linspace(0.0, h, 300001)
    pi = np.where(
        (t <= turn)[:, None], 0.5 * (vi + u) * t[:, None], 0.5 * (vi + u) * turn + u * (t - turn)[:, None]
    )
    pj = rel + vj * t[:, None]
    return float(np.min(np.linalg.norm(pj - pi, axis=1)))


@pytest.mark.parametrize("seed", range(6))
def test_closed_form_miss_matches_a_sampled_trajectory(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rel = rng.uniform(-120, 120, 3)
    vi, vj, u = (rng.normal(size=3) for _ in range(3))
    vi, vj, u = 5 * vi / np.linalg.norm(vi), 5 * vj / np.linalg.norm(vj), 5 * u / np.linalg.norm(u)
    turn = float(rng.uniform(0, 6))
    w = vj - 0.5 * vi

    def a(x: object) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)

    mu2 = miss2(
        a(rel @ rel),
        a(rel @ w),
        a(rel @ vj),
        a(w @ w),
        a(w @ vj),
        a(vj @ vj),
        a(rel @ u),
        a(w @ u),
        a(vj @ u),
        float(u @ u),
        a(turn),
        30.0,
    )
    got = math.sqrt(float(mu2))
    assert got == pytest.approx(brute_miss(rel, vi, vj, u, turn, 30.0), abs=1e-3)


def head_on(offset: float, gap: float = 120.0) -> Fleet:
    """Two fixed-wing UAVs of different swarms flying at each other, `offset` m apart laterally."""
    return Fleet(
        pos=np.array([[0.0, 0.0, 0.0], [gap, offset, 0.0]]),
        vel=np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0]]),
        swarm=np.array([0, 1], dtype=np.int64),
        goal=np.array([[1000.0, 0.0, 0.0], [-1000.0, offset, 0.0]]),
        fixed_wing=np.array([True, True]),
    )


def test_latch_uses_the_turn_aware_miss_of_the_preferred_velocity_with_hysteresis() -> None:
    p = Params(avoidance="vo")
    focal = np.arange(2, dtype=np.int64)
    pi, pj = dense_pairs(2, focal)
    off = np.zeros(2, dtype=np.bool_)
    assert decide(head_on(0.0), focal, pi, pj, off, p).latched.all()  # a collision course
    assert not decide(head_on(40.0), focal, pi, pj, off, p).latched.any()  # passes 40 m apart
    between = head_on(21.5)  # 21.5 m: above d0 + b_on = 20 m, below d0 + b_off = 23 m
    assert not decide(between, focal, pi, pj, off, p).latched.any()
    assert decide(between, focal, pi, pj, ~off, p).latched.all()


def test_head_on_pair_both_turn_to_starboard() -> None:
    p = Params(avoidance="vo")
    fleet = head_on(0.0)
    focal = np.arange(2, dtype=np.int64)
    pi, pj = dense_pairs(2, focal)
    vel, fw = fleet.vel.T.copy(), fleet.fixed_wing
    goal_dir = (fleet.goal - fleet.pos).T / np.linalg.norm(fleet.goal - fleet.pos, axis=1)
    diff = np.concatenate((vel[:, pj] - vel[:, pi], fleet.pos.T[:, pj] - fleet.pos.T[:, pi]))
    other = np.arange(2, dtype=np.int64)
    direction, latched, threats = select(
        vel, fw, goal_dir, focal, pi, pj, other, diff, np.zeros(2, bool), p.avoidance, p
    )
    assert threats.tolist() == [1, 1] and latched.all()
    right = np.cross(fleet.vel, [0.0, 0.0, 1.0])  # starboard of each UAV
    assert all(float(direction[:, k] @ right[k]) > 0.5 for k in range(2))  # both turn right, ≥ 30°


def test_swarm_aim_steers_the_members_parallel_where_the_end_point_draws_them_together() -> None:
    wingmen = Fleet(  # two UAVs of one swarm, 20 m abreast, 60 m before their end point
        pos=np.array([[0.0, -10.0, 0.0], [0.0, 10.0, 0.0]]),
        vel=np.array([[5.0, 0.0, 0.0], [5.0, 0.0, 0.0]]),
        swarm=np.array([0, 0], dtype=np.int64),
        goal=np.array([[60.0, 0.0, 0.0], [60.0, 0.0, 0.0]]),
        fixed_wing=np.array([True, True]),
    )
    focal = np.arange(2, dtype=np.int64)
    pi, pj = dense_pairs(2, focal)
    off = np.zeros(2, dtype=np.bool_)
    swarm_aim = forces(wingmen, focal, pi, pj, off, Params()).tar
    assert np.allclose(swarm_aim, [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # parallel: the spacing stays
    own = Params().with_overrides({"avoidance": dict(OWN_AIM)}, source="test")
    own_aim = forces(wingmen, focal, pi, pj, off, own).tar
    assert own_aim[0, 1] > 0.15 and own_aim[1, 1] < -0.15  # each toward the other


def test_vo_parameters_are_validated() -> None:
    with pytest.raises(ParamsError, match="b_off"):
        Params().with_overrides({"avoidance": {"rule": "vo", "b_on": 9.0, "b_off": 8.0}})
    with pytest.raises(ParamsError, match="avoidance"):
        Params().with_overrides({"avoidance": "orca"})


# --- acceptance with the new rule -------------------------------------------------------------------

PAPER_NAMES = [p.stem for p in PAPER]


@pytest.mark.parametrize("name", PAPER_NAMES + [f"paper-{n}-printed" for n in (1, 2, 4)])
def test_vo_paper_scenarios_a1_a2_a4_a5(name: str) -> None:
    traj = run(name)
    assert min_inter_swarm(traj) >= 15.0  # A1
    assert min_intra_swarm(traj, after_s=20.0) >= 15.0  # A2
    for n in range(len(traj.ids)):  # A4
        track = traj.position[:, n]
        track = track[~np.isnan(track[:, 0])]
        flown = np.sum(np.linalg.norm(np.diff(track, axis=0), axis=1))
        direct = np.linalg.norm(track[0] - traj.target[n])
        assert (flown + np.linalg.norm(track[-1] - traj.target[n])) / direct - 1 <= 0.05, traj.ids[n]
    assert all(t is not None for t in traj.arrival_time.values())  # A5
    assert max(t for t in traj.arrival_time.values() if t is not None) < 170.0


@pytest.mark.parametrize("name", [*PAPER_NAMES, "t1", "t2", "t3", "t4", "t5", "t6"])
def test_vo_a3_hard_constraints_hold_at_every_step(name: str) -> None:
    traj = run(name)
    p = traj.params
    assert np.nanmax(turn_angles(traj)) <= p.theta_max + 1e-9
    pitch = pitch_angles(traj)
    assert np.nanmax(pitch) <= p.pitch_max + 1e-9 and np.nanmin(pitch) >= p.pitch_min - 1e-9
    speed = np.linalg.norm(traj.velocity[1:], axis=-1)  # the initial velocity is the scenario's
    assert np.nanmax(np.abs(speed - p.v0)) <= 1e-9  # all fixed-wing


VARIANTS: dict[str, dict[str, object] | None] = {
    "quadrotor": None,  # every swarm made a quadrotor swarm (spec §8 variant C)
    "tau_c=1": {"tau_c": 1.0},
    "exclusive": {"combine": "exclusive"},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_vo_paper_variants_a1_a3_a5(name: str, variant: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    overrides = VARIANTS[variant]
    if overrides is None:
        sc = Scenario(
            sc.name, sc.description, sc.params, tuple(replace(u, uav_type="quadrotor") for u in sc.uavs)
        )
        overrides = {}
    traj = simulate(sc.with_params(sc.params.with_overrides({**overrides, **VO}, source=variant)))
    p = traj.params
    assert min_inter_swarm(traj) >= 15.0
    assert np.nanmax(turn_angles(traj)) <= p.theta_max + 1e-9
    pitch = pitch_angles(traj)
    assert np.nanmax(pitch) <= p.pitch_max + 1e-9 and np.nanmin(pitch) >= p.pitch_min - 1e-9
    speed = np.linalg.norm(traj.velocity, axis=-1)
    assert np.nanmax(speed) <= p.v0 + 1e-9
    dv = np.linalg.norm(np.diff(traj.velocity, axis=0), axis=-1)
    assert np.nanmax(dv) <= p.a_max * p.dt + 1e-9
    assert all(t is not None for t in traj.arrival_time.values())


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_vo_a6_robust_to_one_metre_jitter_twenty_seeds(name: str) -> None:
    sc = with_rule(load_scenario(SCENARIOS / f"{name}.toml"), "vo")
    for seed in range(20):
        assert min_inter_swarm(simulate(sc.jittered(1.0, seed))) >= 15.0, f"seed {seed}"


@pytest.mark.parametrize("name", ["t1", "t2", "t3", "t4", "t5"])
def test_vo_a7_synthetic_encounters_keep_the_safe_distance(name: str) -> None:
    assert min_inter_swarm(run(name)) >= 15.0


def test_vo_a7_t6_merge_separates() -> None:
    traj = run("t6")
    assert np.linalg.norm(traj.position[-1, 0] - traj.position[-1, 1]) >= 15.0


# --- battery regression (small form of benchmarks/battery.py) -----------------------------------------

# scenes of `zenswarm battery --count 250 --seed 0` that the paper rule fails (its min inter-swarm
# distance in m, from the full battery), chosen small enough to fly in a few seconds each
REGRESSION = {52: 14.89, 237: 13.88, 186: 14.35, 113: 14.24, 162: 5.71, 55: 11.10, 143: 12.71, 140: 6.88}


@cache
def encounter(index: int) -> Scenario:
    seed = scene_seed(0, index)
    return generate_encounter(np.random.default_rng(seed), name=f"enc-s0-{index:04d}", seed=seed).scenario


@pytest.mark.parametrize("index", sorted(REGRESSION))
def test_battery_scenes_failed_by_the_paper_rule_pass_with_vo(index: int) -> None:
    traj = simulate(with_rule(encounter(index), "vo"))
    assert min_inter_swarm(traj) >= 15.0
    assert all(t is not None for t in traj.arrival_time.values()), traj.arrival_time


@pytest.mark.parametrize("index", sorted(REGRESSION))
def test_the_same_scenes_fail_with_the_paper_rule(index: int) -> None:
    traj = simulate(with_rule(encounter(index), "paper"))
    assert min_inter_swarm(traj) == pytest.approx(REGRESSION[index], abs=0.01)
    assert min_inter_swarm(traj) < 15.0


# scenes of the same battery in which members of one swarm came closer than d0 after 20 s when each
# steered for the swarm's one end point (aim = "own"; their min intra-swarm distance in m): a
# quadrotor and a fixed-wing swarm converging on it just before arrival
A2_REGRESSION = {1: 6.00, 30: 10.72}


@pytest.mark.parametrize("index", sorted(A2_REGRESSION))
def test_steering_with_the_swarm_offset_keeps_a2_where_the_one_end_point_did_not(index: int) -> None:
    new = simulate(with_rule(encounter(index), "vo"))
    assert min_intra_swarm(new, after_s=20.0) >= 15.0  # A2
    assert min_inter_swarm(new) >= 15.0  # A1
    assert all(t is not None for t in new.arrival_time.values()), new.arrival_time
    old = simulate(with_rule(encounter(index), OWN_AIM))
    assert min_intra_swarm(old, after_s=20.0) == pytest.approx(A2_REGRESSION[index], abs=0.01)


# scenes of the same battery in which another swarm's UAV passing a swarm at vo's planned miss
# squeezed two of its members below d0 (perfect links, no mate guard; their min intra-swarm distance
# in m without the hull), and what a hull of 40 m leaves of it
SQUEEZE = {176: 9.82, 169: 13.13}
HULL: Rule = (("rule", "vo"), ("hull", 40.0), ("k_mate", 0.0))


@pytest.mark.slow
@pytest.mark.parametrize("index", sorted(SQUEEZE))
def test_a_hull_keeps_a2_where_a_passing_swarm_squeezed_two_members(index: int) -> None:
    old = simulate(with_rule(encounter(index), MATE_OFF))
    assert min_intra_swarm(old, after_s=20.0) == pytest.approx(SQUEEZE[index], abs=0.01)
    new = simulate(with_rule(encounter(index), HULL))
    assert min_intra_swarm(new, after_s=20.0) >= 15.0  # A2
    assert min_inter_swarm(new) >= 15.0  # A1
    assert all(t is not None for t in new.arrival_time.values()), new.arrival_time


# the two worst squeezes of the battery with vo without its mate guard (min intra-swarm distance in
# m, t ≥ 20 s), and the guard (the default: k_mate = 1.5, mate_free) that removes them
# (docs/avoidance-study/intra-swarm.md §5)
GUARD_SQUEEZE = {163: 8.98, 176: 9.82}


@pytest.mark.slow
@pytest.mark.parametrize("index", sorted(GUARD_SQUEEZE))
def test_the_mate_guard_keeps_a2_where_a_passing_swarm_squeezed_two_members(index: int) -> None:
    old = simulate(with_rule(encounter(index), MATE_OFF))
    assert min_intra_swarm(old, after_s=20.0) == pytest.approx(GUARD_SQUEEZE[index], abs=0.01)
    new = simulate(with_rule(encounter(index), "vo"))
    assert min_intra_swarm(new, after_s=20.0) >= 15.0  # A2
    assert min_inter_swarm(new) >= 15.0  # A1
    assert all(t is not None for t in new.arrival_time.values()), new.arrival_time


# --- stale states ------------------------------------------------------------------------------

# sha256 (first 16 hex digits) of the position array of each paper scene flown with `vo` before
# the rule knew the age of a state (commit 71ddb78): perfect links must keep these bit for bit. The
# default aim changed since on purpose (aim = "swarm", the A2 regression below), so they are
# checked with aim = "own", which is that rule exactly.
BEFORE_AGES = {
    "paper-1": "4a809e460a10fd1c",
    "paper-2": "a88d8d613723986c",
    "paper-3": "142a4c412e7fe408",
    "paper-4": "48f41f884559ceb7",
}


@pytest.mark.parametrize("name", sorted(BEFORE_AGES))
def test_vo_with_perfect_links_is_bit_identical_to_the_rule_before_ages(name: str) -> None:
    position = np.ascontiguousarray(run(name, OWN_AIM).position)
    assert hashlib.sha256(position.tobytes()).hexdigest()[:16] == BEFORE_AGES[name]


def test_fresh_ages_are_the_rule_without_ages_and_a_stale_peer_widens_the_latch() -> None:
    p = Params(avoidance="vo")
    focal = np.arange(2, dtype=np.int64)
    pi, pj = dense_pairs(2, focal)
    off = np.zeros(2, dtype=np.bool_)
    for offset in (0.0, 10.0, 21.5, 40.0):
        plain = decide(head_on(offset, 60.0), focal, pi, pj, off, p)
        zero = decide(replace(head_on(offset, 60.0), age=np.zeros(2)), focal, pi, pj, off, p)
        assert np.array_equal(plain.vel, zero.vel) and np.array_equal(plain.latched, zero.latched)
    # 21.5 m passes d0 + b_on = 20 m with fresh states; a 1 s old peer adds
    # v·ω·a²/2 + k_noise·σ = 5·0.5/2 + 2 = 3.25 m, so it latches
    between = head_on(21.5)
    assert not decide(between, focal, pi, pj, off, p).latched.any()
    stale = replace(between, age=np.array([0.0, 1.0]))
    assert decide(stale, focal, pi, pj, off, p).latched.tolist() == [True, False]
    blind = Params().with_overrides({"avoidance": {"rule": "vo", "k_age": 0.0, "k_noise": 0.0}})
    assert not decide(stale, focal, pi, pj, off, blind).latched.any()


STATED = CommParams(delay=1.0, delay_jitter=0.2, loss=0.1, noise=1.0, prediction="constant_velocity")
"""The link conditions the default rule must hold d0 under (docs/avoidance-study/stale-states.md)."""


def stale_run(name: str, comm: CommParams, rule: dict[str, object] | None = None) -> Trajectory:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    table = {"avoidance": {"rule": "vo", **(rule or {})}}
    sc = sc.with_params(sc.params.with_overrides(table, source="test"))
    return simulate(sc.with_comm(comm, 0))


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_vo_keeps_d0_on_the_paper_scenes_under_the_stated_link_conditions(name: str) -> None:
    assert min_inter_swarm(stale_run(name, STATED)) >= 15.0


@pytest.mark.slow
def test_vo_keeps_d0_at_three_seconds_delay_where_the_rule_without_the_allowance_does_not() -> None:
    late = msgspec.structs.replace(STATED, delay=3.0)
    assert min_inter_swarm(stale_run("paper-4", late)) >= 15.0
    # the allowance alone, on the rule it was made for: `aim = "swarm"` (the default) keeps paper-4
    # apart at 3 s even without it (19.6 m), and so does the mate guard (the default; 16.8 m with
    # aim = "own"), so either would hide what this test is about
    own = {"aim": "own", "k_mate": 0.0}
    assert min_inter_swarm(stale_run("paper-4", late, own)) >= 15.0
    assert min_inter_swarm(stale_run("paper-4", late, {**own, "k_age": 0.0, "k_noise": 0.0})) < 15.0


def test_a_state_older_than_max_age_is_left_out_and_no_longer_blinds_the_choice() -> None:
    # a range-only link holds a peer that left range where it was, for ever (prediction "none", no
    # timeout); in the 1000-UAV crossing such ghosts, 12-45 s old, came within D_safe2: their
    # allowance (≈ 200-2500 m) made every candidate unsafe and alone decided the choice, so the
    # UAV flew into a fresh threat (docs/avoidance-study/dense-crossing.md)
    from zenswarm.compiled import decide as decide_on

    pair = head_on(0.0, 60.0)
    ghost = Fleet(
        pos=np.vstack((pair.pos, [[40.0, 120.0, 0.0]])),
        vel=np.vstack((pair.vel, [[0.0, -5.0, 0.0]])),
        swarm=np.array([0, 1, 2], dtype=np.int64),
        goal=np.vstack((pair.goal, [[40.0, -1000.0, 0.0]])),
        fixed_wing=np.array([True, True, True]),
        age=np.array([0.0, 0.0, 20.0]),
    )
    focal = np.array([0], dtype=np.int64)
    pi, pj = dense_pairs(3, focal)
    pi2, pj2 = dense_pairs(2, focal)
    p = Params(avoidance="vo")
    keep_all = Params().with_overrides({"avoidance": {"rule": "vo", "max_age": math.inf}})
    without = decide(pair, focal, pi2, pj2, np.zeros(1, dtype=np.bool_), p)
    for path in ("numpy", "compiled"):
        got = decide_on(ghost, focal, pi, pj, np.zeros(2, dtype=np.bool_), p, path=path)
        assert np.array_equal(got.vel, without.vel) and got.latched.tolist() == [True, False]
        old = decide_on(ghost, focal, pi, pj, np.zeros(2, dtype=np.bool_), keep_all, path=path)
        assert old.latched.tolist() == [True, True] and not np.array_equal(old.vel, without.vel)
