"""Encounter-battery generator (zenswarm.battery) and the `battery` / `battery-run` commands."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from zenswarm.analysis.battery_run import scene_metrics
from zenswarm.battery import (
    EncounterConfig,
    generate_battery,
    generate_encounter,
    scene_seed,
    write_battery,
)
from zenswarm.cli import main
from zenswarm.params import Params
from zenswarm.scenario import load_scenario
from zenswarm.trajectory import Trajectory

BATTERY = generate_battery(40, 0)


def _circular_gap(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def test_same_seed_same_files(tmp_path: Path) -> None:
    a = write_battery(generate_battery(6, 11), tmp_path / "a")
    b = write_battery(generate_battery(6, 11), tmp_path / "b")
    assert [p.name for p in a] == [p.name for p in b]
    assert all(pa.read_bytes() == pb.read_bytes() for pa, pb in zip(a, b, strict=True))
    other = generate_battery(6, 12)
    assert all(e.toml != o.toml for e, o in zip(generate_battery(6, 11), other, strict=True))


def test_scene_regenerates_from_its_recorded_seed(tmp_path: Path) -> None:
    enc = BATTERY[7]
    path = write_battery([enc], tmp_path)[0]
    loaded = load_scenario(path)
    assert loaded.seed == enc.seed == scene_seed(0, 7)
    assert f"scene seed {enc.seed}" in loaded.description
    again = generate_encounter(
        np.random.default_rng(loaded.seed), name=enc.name, seed=enc.seed, note="battery seed 0, scene 7"
    )
    assert again.toml == enc.toml


def test_every_generated_file_loads_and_matches(tmp_path: Path) -> None:
    paths = write_battery(BATTERY, tmp_path)
    assert len({p.name for p in paths}) == len(BATTERY)
    for enc, path in zip(BATTERY, paths, strict=True):
        sc = load_scenario(path)
        assert sc.name == enc.name
        assert len(sc.uavs) == sum(len(s.positions) for s in enc.swarms)
        assert sc.params.d0 == 15.0
        assert sc.params.t_max == enc.t_max


def test_counts_bearings_offsets_in_range() -> None:
    cfg = EncounterConfig()
    seen_swarm_counts = set()
    for enc in BATTERY:
        n = len(enc.swarms)
        seen_swarm_counts.add(n)
        assert 2 <= n <= 6
        bearings = [s.bearing_deg for s in enc.swarms]
        for i in range(n):
            for j in range(i + 1, n):
                assert _circular_gap(bearings[i], bearings[j]) >= 30.0 - 1e-3
        for s in enc.swarms:
            assert 3 <= len(s.positions) <= 10
            assert abs(s.altitude_offset_m) <= 15.0
            assert abs(s.timing_offset_s) <= 10.0
            assert s.uav_type in ("fixed_wing", "quadrotor")
            # the initial heading points back along the bearing, i.e. toward the region
            heading = math.degrees(math.atan2(-s.velocity[1], -s.velocity[0])) % 360.0
            assert _circular_gap(heading, s.bearing_deg) < 1e-3  # bearings are recorded to 0.001°
            assert math.isclose(math.hypot(*s.velocity), cfg.v0, rel_tol=1e-8)
    assert seen_swarm_counts == {2, 3, 4, 5, 6}
    assert {s.uav_type for e in BATTERY for s in e.swarms} == {"fixed_wing", "quadrotor"}


def test_geometry_is_realistic() -> None:
    for enc in BATTERY:
        assert 400.0 <= enc.start_distance_m <= 600.0
        assert enc.min_initial_inter_distance_m >= 100.0
        longest = 0.0
        for s in enc.swarms:
            pos = np.array(s.positions)
            centroid = pos.mean(axis=0)
            aim, target = np.array(s.aim), np.array(s.target)
            assert math.hypot(aim[0], aim[1]) <= 20.0 + 1e-9
            start_r = np.linalg.norm(centroid[:2] - aim[:2])
            assert 400.0 - 50.0 - 1.0 <= start_r <= 600.0 + 50.0 + 1.0
            # the target is on the far side, about as far beyond the region as the start is before it
            assert np.dot(centroid[:2] - aim[:2], target[:2] - aim[:2]) < 0
            assert math.isclose(np.linalg.norm(target[:2] - aim[:2]), enc.start_distance_m, abs_tol=1e-2)
            d = np.linalg.norm(pos[:, None] - pos[None], axis=2)[np.triu_indices(len(pos), 1)]
            assert d.min() >= 15.0  # intra-swarm spacing >= d0
            assert np.ptp(pos[:, 2]) <= 30.0  # compact: at most 3 layers (+ jitter)
            longest = max(longest, float(np.linalg.norm(target - centroid)))
        assert enc.t_max >= longest / 5.0 + 60.0


def test_uav_type_can_be_fixed() -> None:
    for kind in ("fixed_wing", "quadrotor"):
        battery = generate_battery(5, 3, EncounterConfig(uav_type=kind))
        assert {u.uav_type for e in battery for u in e.scenario.uavs} == {kind}


def test_infeasible_config_is_rejected() -> None:
    with pytest.raises(ValueError, match="cannot be"):
        EncounterConfig(n_swarms=(2, 13))
    with pytest.raises(ValueError, match="closer than d0"):
        EncounterConfig(spacing_m=12.0)


def test_scene_metrics_on_a_known_trajectory() -> None:
    # two UAVs of different swarms on parallel lines 10 m apart; B arrives (NaN) after two steps
    t = np.array([0.0, 1.0, 2.0, 3.0])
    pos = np.full((4, 3, 3), np.nan)
    pos[:, 0] = [[0, 0, 0], [5, 0, 0], [10, 0, 0], [15, 0, 0]]
    pos[:3, 1] = [[0, 30, 0], [5, 20, 0], [10, 10, 0]]
    pos[:, 2] = [[0, -40, 0], [5, -40, 0], [10, -40, 0], [15, -40, 0]]  # same swarm as uav1
    traj = Trajectory(
        scenario="known",
        engine="test",
        params=Params(),
        t=t,
        ids=["uav1", "uav2", "uav3"],
        swarm=["A", "B", "A"],
        uav_type=["fixed_wing"] * 3,
        target=np.array([[20.0, 0, 0], [10.0, 0, 0], [15.0, -40, 0]]),
        position=pos,
        velocity=np.zeros_like(pos),
        arrival_time={"A": None, "B": 2.0},
    )
    m = scene_metrics(traj, 15.0)
    assert m["min_inter_swarm_distance_m"] == pytest.approx(10.0)
    assert m["min_inter_swarm_pair"] == ["uav1", "uav2"]
    assert m["min_inter_swarm_time_s"] == 2.0
    assert m["violating_pairs"] == 1  # only (uav1, uav2) came within 15 m; (uav2, uav3) stayed >= 40 m
    assert m["all_arrived"] is False
    # uav2 flew 2·√125 toward a target √(100+900) away and stopped 10 m short of it (A4)
    assert m["max_path_overhead"] == pytest.approx((2 * math.sqrt(125) + 10) / math.sqrt(1000) - 1, abs=1e-4)


def test_battery_and_battery_run_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bat"
    args = ["battery", "--count", "3", "--seed", "5", "--out", str(out), "--swarms", "2", "--uavs", "3"]
    assert main([*args, "--start-distance", "180", "220"]) == 0
    files = sorted(out.glob("*.toml"))
    assert [f.name for f in files] == [f"enc-s5-{i:04d}.toml" for i in range(3)]
    capsys.readouterr()
    report = tmp_path / "res.json"
    assert main(["battery-run", str(out), "--workers", "2", "--json", str(report)]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "[3/3]" in captured.err  # one progress line per finished scene when stderr is not a terminal
    for f in files:
        assert f.stem in text
    assert "pass rate" in text
    doc = json.loads(report.read_text())
    rows = doc["scenes"]
    assert [r["scene"] for r in rows] == [f.stem for f in files]
    for r in rows:
        assert "error" not in r
        assert r["swarms"] == 2
        assert r["uavs"] == 6
        assert 0.0 < r["min_inter_swarm_distance_m"] < 300.0
        assert 0.0 <= r["max_path_overhead"] < 0.5
        assert r["passed"] == (r["min_inter_swarm_distance_m"] >= 15.0 and r["all_arrived"])
    summary = doc["summary"]
    assert summary["scenes"] == 3
    assert summary["passed"] == sum(r["passed"] for r in rows)
    assert f"pass rate {summary['passed']}/3" in text


def test_battery_run_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["battery-run", str(tmp_path)]) == 2
    assert "no *.toml" in capsys.readouterr().err
    (tmp_path / "bad.toml").write_text('name = "x"\n')
    assert main(["battery-run", str(tmp_path)]) == 2
    assert "bad.toml" in capsys.readouterr().err
