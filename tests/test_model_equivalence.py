"""Bit-equality invariants of the optimised model and engine.

(a) `decide` with every UAV as focal (the engine) equals `decide` with one focal UAV and its own
    pairs (a UAV process), bit for bit, for every UAV and every code path;
(b) dense and KD-tree candidate pairs give bit-equal trajectories;
(c) paper scenarios 1-4 give the same results as before the optimisation (golden literals).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks.scenes import grid_scene
from zenswarm.engine import Engine, candidate_pairs, interaction_range, simulate
from zenswarm.model import Fleet, decide, dense_pairs
from zenswarm.params import Params
from zenswarm.scenario import Scenario, Uav, load_scenario
from zenswarm.trajectory import Trajectory

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

PAPER = {"avoidance": "paper"}
VARIANTS: dict[str, dict[str, object]] = {
    # the paper's CPA rule (zenswarm.avoidance.paper) and the model's code paths
    "paper": PAPER,
    "tau_c": {**PAPER, "tau_c": 1.0},
    "exclusive": {**PAPER, "combine": "exclusive"},
    "plain": {**PAPER, "alignment_mode": "plain"},
    "h_only": {"avoidance": {"rule": "paper", "direction": "h_only"}},
    "eq32_literal": {"avoidance": {"rule": "paper", "magnitude": "eq32_literal"}},
    "raw_target": {**PAPER, "target_mode": "raw"},
    "no_safety_net": {**PAPER, "inter_sep_net": False},
    "no_alignment": {**PAPER, "w2": 0.0},
    # wide envelope: quadrotors change speed and turn hard, so the turn/pitch/acceleration branches run
    "agile": {**PAPER, "theta_max": 0.6, "a_max": 20.0, "pitch_max": 0.3, "pitch_min": -0.3, "tau_c": 0.3},
    # the turn-aware joint velocity selection rule (zenswarm.avoidance.vo) and its code paths
    "vo": {"avoidance": "vo"},
    "vo_tau_c": {"avoidance": "vo", "tau_c": 1.0},
    "vo_exclusive": {"avoidance": "vo", "combine": "exclusive"},
    "vo_raw_target": {"avoidance": "vo", "target_mode": "raw"},
    "vo_no_safety_net": {"avoidance": "vo", "inter_sep_net": False},
    "vo_wide_buffer": {"avoidance": {"rule": "vo", "b_on": 40.0, "b_off": 60.0}},  # most pairs latched
    "vo_hull": {"avoidance": {"rule": "vo", "hull": 40.0}},  # mates checked as flying the candidate
    "vo_hull_wide": {"avoidance": {"rule": "vo", "hull": 80.0, "b_on": 40.0, "b_off": 60.0, "aim": "own"}},
    # the mate guard (step 8; "vo" has it: k_mate = 1.5, mate_free): off (the rule before), only in
    # the choice of UAVs with a threat, also for UAVs that close a mate (mate_free), with a hull, and
    # wide (far mates, a long horizon, a wide margin, a strong cost)
    "vo_no_mate_guard": {"avoidance": {"rule": "vo", "k_mate": 0.0}},
    "vo_mate_guard": {"avoidance": {"rule": "vo", "k_mate": 1.5, "mate_free": False}},
    "vo_mate_free": {"avoidance": {"rule": "vo", "k_mate": 1.5, "mate_free": True}},
    "vo_mate_hull": {"avoidance": {"rule": "vo", "k_mate": 1.5, "mate_free": True, "hull": 40.0}},
    "vo_mate_wide": {
        "avoidance": {
            "rule": "vo",
            "k_mate": 10.0,
            "mate_free": True,
            "mate_radius": 80.0,
            "mate_horizon": 8.0,
            "mate_margin": 5.0,
        }
    },
    "vo_agile": {
        "avoidance": {"rule": "vo", "yaw_count": 3, "pitch_count": 1},
        "theta_max": 0.6,
        "a_max": 20.0,
        "pitch_max": 0.3,
        "pitch_min": -0.3,
    },
}


TYPES = ["fixed_wing", "quadrotor", "mixed"]


def random_fleet(rng: np.random.Generator, types: str) -> Fleet:
    """4 swarms of 2-6 UAVs within ~150 m, on head-on, crossing and overtaking courses.

    `types` is "fixed_wing", "quadrotor" or "mixed" (per swarm).
    """
    pos, vel, swarm, goal, fixed = [], [], [], [], []
    headings = rng.permutation([0.0, math.pi, math.pi / 2, 0.2])  # head-on, crossing, overtaking pairs
    for s, heading in enumerate(headings):
        centre = rng.uniform(-60.0, 60.0, 3) * np.array([1.0, 1.0, 0.2])
        is_fixed = types == "fixed_wing" or (types == "mixed" and s % 2 == 0)
        for _ in range(int(rng.integers(2, 7))):
            h = heading + rng.normal(0.0, 0.05)
            speed = 5.0 if is_fixed else rng.uniform(0.0, 5.0) if rng.random() < 0.8 else 0.0
            climb = rng.normal(0.0, 0.1)
            v = speed * np.array(
                [math.cos(h) * math.cos(climb), math.sin(h) * math.cos(climb), math.sin(climb)]
            )
            pos.append(centre + rng.normal(0.0, 12.0, 3))
            vel.append(v)
            swarm.append(s)
            goal.append(centre + 1000.0 * np.array([math.cos(heading), math.sin(heading), 0.0]))
            fixed.append(is_fixed)
    return Fleet(
        pos=np.array(pos),
        vel=np.array(vel),
        swarm=np.array(swarm, dtype=np.int64),
        goal=np.array(goal),
        fixed_wing=np.array(fixed, dtype=np.bool_),
    )


def assert_one_focal_equals_all(fleet: Fleet, latch: np.ndarray, p: Params) -> int:
    """Check invariant (a) for every UAV; `latch` is an (N, N) matrix; returns the number of threats."""
    n = len(fleet.pos)
    focal = np.arange(n, dtype=np.int64)
    pi, pj = dense_pairs(n, focal)
    every = decide(fleet, focal, pi, pj, latch[pi, pj], p)
    near_i, near_j = candidate_pairs(fleet.pos, p, "kdtree")
    for i in range(n):
        for ii, jj in (
            dense_pairs(n, np.array([i], dtype=np.int64)),
            (near_i[near_i == i], near_j[near_i == i]),
        ):
            one = decide(fleet, np.array([i], dtype=np.int64), ii, jj, latch[ii, jj], p)
            assert np.array_equal(one.vel[0], every.vel[i]), (i, one.vel[0] - every.vel[i])
            assert one.threats[0] == every.threats[i]
            mine = pi == i
            expect = np.zeros((n, n), dtype=bool)
            expect[pi[mine], pj[mine]] = every.latched[mine]
            assert np.array_equal(one.latched, expect[ii, jj])
    return int(every.threats.sum())


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("types", TYPES)
def test_one_focal_equals_all_focal_on_random_fleets(variant: str, types: str) -> None:
    p = Params().with_overrides(VARIANTS[variant], source="test")
    rng = np.random.default_rng([sorted(VARIANTS).index(variant), TYPES.index(types)])
    threats = 0
    for _ in range(3):
        fleet = random_fleet(rng, types)
        n = len(fleet.pos)
        latch = rng.random((n, n)) < 0.3
        threats += assert_one_focal_equals_all(fleet, latch, p)
    assert threats > 0  # the CPA path ran


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_one_focal_equals_all_focal_on_exact_reversals(variant: str) -> None:
    # goals exactly behind: u_des = −u_old, the turn plane is undefined and starboard() is used;
    # the third UAV is vertical (starboard's own fallback), the fourth stands still (quadrotor)
    p = Params().with_overrides(VARIANTS[variant], source="test")
    fleet = Fleet(
        pos=np.array([[0.0, 0.0, 0.0], [40.0, 5.0, 0.0], [0.0, 90.0, 3.0], [60.0, 60.0, 0.0]]),
        vel=np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, 5.0], [0.0, 0.0, 0.0]]),
        swarm=np.array([0, 1, 2, 3], dtype=np.int64),
        goal=np.array([[-1000.0, 0.0, 0.0], [1040.0, 5.0, 0.0], [0.0, 90.0, -1000.0], [60.0, 60.0, 0.0]]),
        fixed_wing=np.array([True, False, True, False]),
    )
    assert_one_focal_equals_all(fleet, np.zeros((4, 4), dtype=bool), p)


@pytest.mark.parametrize("paper", [1, 2, 3, 4])
def test_one_focal_equals_all_focal_on_paper_states(paper: int) -> None:
    engine = Engine(load_scenario(SCENARIOS / f"paper-{paper}.toml"))
    checked = 0
    for target in (0, 200, 260, 320, 380):
        while engine.step_count < target:
            engine.step()
        g = np.flatnonzero(engine.active)
        f = engine.fleet
        fleet = Fleet(engine.pos[g], engine.vel[g], f.swarm[g], f.goal[g], f.fixed_wing[g])
        latch = engine.latched()[np.ix_(g, g)]
        checked += assert_one_focal_equals_all(fleet, latch, engine.params)
    assert checked > 0


def test_kdtree_pairs_are_the_in_range_dense_pairs() -> None:
    sc = grid_scene(120, seed=3)
    pos = sc.fleet().pos
    p = sc.params
    di, dj = candidate_pairs(pos, p, "dense")
    ki, kj = candidate_pairs(pos, p, "kdtree")
    d = np.linalg.norm(pos[dj] - pos[di], axis=1)
    near = d <= interaction_range(p)
    assert np.array_equal(di[near], ki)
    assert np.array_equal(dj[near], kj)


def _same(a: Trajectory, b: Trajectory) -> bool:
    return (
        np.array_equal(a.position, b.position, equal_nan=True)
        and np.array_equal(a.velocity, b.velocity, equal_nan=True)
        and a.arrival_time == b.arrival_time
    )


def test_dense_and_kdtree_trajectories_are_bit_equal() -> None:
    sc = grid_scene(100, quadrotor_every=3, seed=2)
    sc = sc.with_params(sc.params.with_overrides({"t_max": 20.0}, source="test"))
    dense = simulate(sc, neighbours="dense")
    kdtree = simulate(sc, neighbours="kdtree")
    assert dense.steps == 200
    assert _same(dense, kdtree)


def test_dense_and_kdtree_trajectories_are_bit_equal_with_the_vo_rule() -> None:
    sc = grid_scene(100, quadrotor_every=3, seed=2)
    sc = sc.with_params(sc.params.with_overrides({"t_max": 20.0, "avoidance": "vo"}, source="test"))
    dense = simulate(sc, neighbours="dense")
    kdtree = simulate(sc, neighbours="kdtree")
    assert dense.steps == 200
    assert _same(dense, kdtree)


def test_kdtree_pairs_reach_as_far_as_the_rule_reads() -> None:
    """vo's hull reads mates beyond D_safe1 and D_safe2: the candidate pairs reach them
    (`AvoidanceParams.reach` joins `interaction_range`), so the KD-tree still equals the dense pairs
    (without the hull's radius in the range they differ)."""
    sc = grid_scene(100, spacing=60.0, seed=2)  # swarms wider than 150 m
    p = sc.params.with_overrides({"t_max": 10.0, "avoidance": {"rule": "vo", "hull": 220.0}}, source="test")
    sc = sc.with_params(p)
    assert interaction_range(p) == 220.0
    assert _same(simulate(sc, neighbours="dense"), simulate(sc, neighbours="kdtree"))


def test_arrival_and_removal_keep_dense_and_kdtree_equal() -> None:
    # swarms reach their goals at different times, so the active set shrinks during the run
    base = grid_scene(60, seed=4)
    uavs = tuple(
        Uav(
            u.id,
            u.swarm,
            u.uav_type,
            (u.target[0] * 0.05, u.target[1] * 0.05, u.target[2]),
            u.position,
            u.velocity,
        )
        for u in base.uavs
    )
    p = base.params.with_overrides({"t_max": 40.0}, source="test")
    sc = Scenario(base.name, base.description, p, uavs)
    dense, kdtree = simulate(sc, neighbours="dense"), simulate(sc, neighbours="kdtree")
    assert sum(t is not None for t in dense.arrival_time.values()) >= 2
    assert _same(dense, kdtree)


def min_inter_swarm(traj: Trajectory) -> float:
    p = traj.position
    d = np.sqrt(((p[:, :, None, :] - p[:, None, :, :]) ** 2).sum(axis=-1))
    labels = np.array(traj.swarm)
    return float(np.nanmin(np.where((labels[:, None] != labels[None, :])[None], d, np.nan)))


# Recorded with the engine before the optimisation (commit ae39d19): min inter-swarm distance [m],
# number of steps and arrival times [s] per swarm label.
GOLDEN = {
    1: (15.637867018511221, 1546, [153.70000000000002, 154.60000000000002]),
    2: (15.653889325609434, 1550, [154.10000000000002, 155.0]),
    3: (15.531406327809787, 1537, [153.70000000000002, 153.0]),
    4: (15.602925776491325, 1549, [154.20000000000002, 154.9, 153.0]),
}


@pytest.mark.parametrize("paper", sorted(GOLDEN))
def test_paper_scenarios_match_the_golden_results(paper: int) -> None:
    distance, steps, arrivals = GOLDEN[paper]
    traj = simulate(load_scenario(SCENARIOS / f"paper-{paper}.toml"))
    assert traj.steps == steps
    assert [traj.arrival_time[label] for label in sorted(traj.arrival_time)] == arrivals
    assert min_inter_swarm(traj) == pytest.approx(distance, abs=1e-12)
