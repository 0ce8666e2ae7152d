"""Acceptance targets A1-A7 of docs/spec/model.md §5.3 on the paper's scenarios and the synthetic tests."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from tests.helpers import PAPER, SCENARIOS, min_inter_swarm, min_intra_swarm, pitch_angles, turn_angles
from zenswarm.engine import simulate
from zenswarm.scenario import Scenario, load_scenario
from zenswarm.trajectory import Trajectory

VARIANTS = {
    "default": {},
    "quadrotor": None,  # every swarm made a quadrotor swarm (spec §8 variant C)
    "tau_c=1": {"tau_c": 1.0},
    "exclusive": {"combine": "exclusive"},
}


def as_quadrotors(sc: Scenario) -> Scenario:
    from dataclasses import replace

    quads = tuple(replace(u, uav_type="quadrotor") for u in sc.uavs)
    return Scenario(sc.name, sc.description, sc.params, quads)


@cache
def run(name: str, variant: str = "default") -> Trajectory:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    overrides = VARIANTS[variant]
    if overrides is None:
        return simulate(as_quadrotors(sc))
    sc = sc.with_params(sc.params.with_overrides(overrides, source=variant))
    return simulate(sc)


PAPER_NAMES = [p.stem for p in PAPER]


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a1_inter_swarm_pairs_keep_the_safe_distance(name, variant):
    assert min_inter_swarm(run(name, variant)) >= 15.0


@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a1_minimum_is_just_above_the_safe_distance_like_the_paper(name):
    # the paper reports 15.02-15.04 m; the spec's prototype 15.53-15.65 m with m_on = 0.5 m
    assert 15.0 <= min_inter_swarm(run(name)) < 16.0


@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a2_intra_swarm_spacing_after_self_organisation(name):
    assert min_intra_swarm(run(name), after_s=20.0) >= 15.0


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a3_hard_constraints_hold_at_every_step(name, variant):
    traj = run(name, variant)
    p = traj.params
    turns = turn_angles(traj)
    assert np.nanmax(turns) <= p.theta_max + 1e-9
    pitch = pitch_angles(traj)
    assert np.nanmax(pitch) <= p.pitch_max + 1e-9 and np.nanmin(pitch) >= p.pitch_min - 1e-9
    speed = np.linalg.norm(traj.velocity, axis=-1)
    fixed = np.array([t == "fixed_wing" for t in traj.uav_type])
    if fixed.any():
        assert np.nanmax(np.abs(speed[:, fixed] - p.v0)) <= 1e-9
    if (~fixed).any():
        assert np.nanmax(speed[:, ~fixed]) <= p.v0 + 1e-9
        dv = np.linalg.norm(np.diff(traj.velocity[:, ~fixed], axis=0), axis=-1)
        assert np.nanmax(dv) <= p.a_max * p.dt + 1e-9


def test_arrived_uavs_are_nan_after_their_arrival_sample():
    traj = run("paper-1")
    for n, label in enumerate(traj.swarm):
        k = round(traj.arrival_time[label] / traj.params.dt)
        assert np.isfinite(traj.position[: k + 1, n]).all()
        assert np.isnan(traj.position[k + 1 :, n]).all()


@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a4_path_overhead_at_most_five_percent(name):
    traj = run(name)
    for n in range(len(traj.ids)):
        track = traj.position[:, n]
        track = track[~np.isnan(track[:, 0])]
        flown = np.sum(np.linalg.norm(np.diff(track, axis=0), axis=1))
        direct = np.linalg.norm(track[0] - traj.target[n])
        overhead = (flown + np.linalg.norm(track[-1] - traj.target[n])) / direct - 1
        assert overhead <= 0.05, traj.ids[n]


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a5_all_swarms_arrive_before_t_max(name, variant):
    traj = run(name, variant)
    assert all(t is not None for t in traj.arrival_time.values()), traj.arrival_time
    assert traj.t[-1] < traj.params.t_max
    # about 154-156 s in the spec's prototype (≈ 790-800 m at 5 m/s)
    assert 140.0 < max(t for t in traj.arrival_time.values() if t is not None) < 170.0


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_NAMES)
def test_a6_robust_to_one_metre_jitter_twenty_seeds(name):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    worst = math.inf
    for seed in range(20):
        traj = simulate(sc.jittered(1.0, seed))
        worst = min(worst, min_inter_swarm(traj))
        assert worst >= 15.0, f"seed {seed}"


@pytest.mark.parametrize("name", ["t1", "t2", "t3", "t4", "t5"])
def test_a7_synthetic_encounters_keep_the_safe_distance(name):
    assert min_inter_swarm(run(name)) >= 15.0


def test_a7_t6_merge_separates_through_the_safety_net():
    traj = run("t6")
    final = np.linalg.norm(traj.position[-1, 0] - traj.position[-1, 1])
    assert traj.t[-1] == pytest.approx(60.0)
    assert final >= 15.0
    off = load_scenario(SCENARIOS / "t6.toml")
    off = off.with_params(off.params.with_overrides({"inter_sep_net": False}, source="test"))
    stuck = simulate(off)
    assert np.linalg.norm(stuck.position[-1, 0] - stuck.position[-1, 1]) < 7.0  # without the net: 6 m


def test_printed_uav5_altitude_also_passes():
    for n in (1, 2, 4):
        assert min_inter_swarm(run(f"paper-{n}-printed")) >= 15.0


@pytest.mark.parametrize(
    ("overrides", "below"),
    [
        (
            {"avoidance": {"direction": "h_only"}},
            ["t1", "t4"],
        ),  # literal eq 32 direction: no avoidance at h = 0
        (
            {"avoidance": {"m_on": 0.0, "m_off": 0.0}},
            ["paper-1", "paper-4"],
        ),  # no margin: just below 15 m (X4)
    ],
)
def test_paper_literal_ablations_fail_as_the_spec_reports(overrides, below):
    for name in below:
        sc = load_scenario(SCENARIOS / f"{name}.toml")
        traj = simulate(sc.with_params(sc.params.with_overrides(overrides, source="ablation")))
        assert min_inter_swarm(traj) < 15.0, name


def test_same_scenario_gives_the_same_result_and_file_order_does_not_matter(tmp_path):
    text = (SCENARIOS / "paper-4.toml").read_text()
    head, *swarms = text.split("[[swarm]]")
    reordered = head + "".join("[[swarm]]" + s for s in reversed(swarms))
    f = tmp_path / "reordered.toml"
    f.write_text(reordered)
    a, b = run("paper-4"), simulate(load_scenario(f))
    assert a.ids == b.ids
    assert np.array_equal(a.position, b.position, equal_nan=True)
    again = simulate(load_scenario(SCENARIOS / "paper-4.toml"))
    assert np.array_equal(a.position, again.position, equal_nan=True)
