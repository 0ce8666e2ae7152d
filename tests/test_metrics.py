"""Run metrics on a hand-built Trajectory, the running variant, and paper-1 against docs/spec/model.md §8."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.helpers import PAPER, min_inter_swarm, min_intra_swarm
from tests.helpers import pair_distances as oracle_distances
from zenswarm.analysis import running_metrics
from zenswarm.analysis.fitness import F1, order_parameters
from zenswarm.analysis.metrics import METRIC_KEYS, pair_distances, pair_minima, run_metrics
from zenswarm.analysis.running_metrics import RunningMetrics, running_metrics_of
from zenswarm.analysis.separation import INTRA_SETTLE_S, Separation, trajectory_separation
from zenswarm.engine import simulate
from zenswarm.params import Params
from zenswarm.scenario import load_scenario
from zenswarm.trajectory import Trajectory

NAN3 = [math.nan] * 3


def yaw(a: float, v: float = 5.0) -> list[float]:
    return [v * math.cos(a), v * math.sin(a), 0.0]


def hand_trajectory(turn: float = 0.1) -> Trajectory:
    """uav1, uav2 (swarm A) and uav3 (swarm B) at t = 0, 10, 20, 30, 40 s; swarm B leaves after t = 30 s.

    d13 = 30, 13, 12, 18 m (min 12 m at t = 20 s; two samples below d0 = 15 m); d12 = 20, 21, 20, 20, 20 m.
    uav1 zig-zags its heading 0, +turn, 0, +turn, 0 (three reversals) and detours via (1, 1, 0).
    """
    pos = np.array(
        [
            [[0, 0, 0], [0, -20, 0], [0, 30, 0]],
            [[1, 1, 0], [1, -20, 0], [1, 14, 0]],
            [[2, 0, 0], [2, -20, 0], [2, 12, 0]],
            [[3, 0, 0], [3, -20, 0], [3, 18, 0]],
            [[4, 0, 0], [4, -20, 0], NAN3],
        ],
        dtype=float,
    )
    pitched = [5 * math.cos(0.3), 0.0, 5 * math.sin(0.3)]
    vel = np.array(
        [
            [yaw(0.0), pitched, [0, -4, 0]],
            [yaw(turn), pitched, [0, -4, 0]],
            [yaw(0.0), pitched, [0, -4, 0]],
            [yaw(turn), pitched, [0, -4, 0]],
            [yaw(0.0), pitched, NAN3],
        ],
        dtype=float,
    )
    return Trajectory(
        scenario="hand",
        engine="test",
        params=Params(),
        t=np.arange(5) * 10.0,
        ids=["uav1", "uav2", "uav3"],
        swarm=["A", "A", "B"],
        uav_type=["fixed_wing"] * 3,
        target=np.array([[10.0, 0, 0], [10.0, -20, 0], [3.0, 0, 0]]),
        position=pos,
        velocity=vel,
        arrival_time={"A": None, "B": 30.0},
    )


def test_hand_trajectory_metrics():
    tr = hand_trajectory()
    m = run_metrics(tr)
    assert set(METRIC_KEYS) <= set(m)
    json.dumps(m, allow_nan=False)  # plain JSON
    assert (m["scenario"], m["engine"], m["n_uavs"], m["steps"], m["t_end_s"]) == ("hand", "test", 3, 4, 40.0)
    assert m["all_arrived"] is False
    assert m["arrival_time_s"] == {"A": None, "B": 30.0}
    assert m["safe_distance_m"] == 15.0
    assert m["min_inter_swarm_distance_m"] == pytest.approx(12.0)
    assert m["min_inter_swarm_pair"] == ["uav1", "uav3"]
    assert m["min_inter_swarm_time_s"] == 20.0
    assert m["violations"] == 2
    assert m["min_intra_swarm_distance_m"] == pytest.approx(20.0)
    assert m["min_intra_swarm_time_s"] == 20.0
    assert m["max_turn_rad_per_step"] == pytest.approx(0.1)
    assert m["max_turn_reversals"] == 3
    assert m["per_uav"]["uav2"]["turn_reversals"] == 0
    assert m["max_abs_pitch_rad"] == pytest.approx(0.3)
    assert m["max_speed_deviation_mps"] == pytest.approx(1.0)  # uav3 flies 4 m/s, v0 = 5
    overhead1 = (2 + 2 * math.sqrt(2) + 6) / 10 - 1
    assert m["per_uav"]["uav1"]["path_overhead"] == pytest.approx(overhead1)
    assert m["per_uav"]["uav2"]["path_overhead"] == pytest.approx(0.0, abs=1e-12)
    l3 = math.sqrt(1 + 16**2) + math.sqrt(1 + 2**2) + math.sqrt(1 + 6**2)
    overhead3 = (l3 + 18) / math.hypot(3, 30) - 1
    assert m["per_uav"]["uav3"]["path_overhead"] == pytest.approx(overhead3)
    assert m["max_path_overhead"] == pytest.approx(max(overhead1, overhead3))
    op = order_parameters(tr.position, tr.velocity, tr.swarm, d_col=15.0)
    assert (m["xi_col"], m["xi_cor"], m["xi_vel"]) == pytest.approx((op.xi_col, op.xi_cor, op.xi_vel))
    assert m["xi_vel"] == pytest.approx((4 * 14 / 3 + 5) / 5)
    f_speed = F1(m["xi_vel"], 5.0, 1.5)
    assert m["fitness"] == pytest.approx(m["xi_cor"] * (1e-4 / (m["xi_col"] + 1e-4)) ** 2 * f_speed)


def test_small_turns_are_not_reversals():
    m = run_metrics(hand_trajectory(turn=0.009))  # below 0.2·θ_max = 0.01 rad
    assert m["max_turn_reversals"] == 0
    assert m["max_turn_rad_per_step"] == pytest.approx(0.009)
    assert run_metrics(hand_trajectory(turn=0.011))["max_turn_reversals"] == 3


def test_turn_angle_is_accurate_for_tiny_turns():
    m = run_metrics(hand_trajectory(turn=1e-9))
    assert m["max_turn_rad_per_step"] == pytest.approx(1e-9, rel=1e-6)


def test_one_swarm_has_no_inter_swarm_figures():
    tr = hand_trajectory()
    one = Trajectory(**{**{f: getattr(tr, f) for f in tr.__dataclass_fields__}, "swarm": ["A", "A", "A"]})
    m = run_metrics(one)
    assert m["min_inter_swarm_distance_m"] is None
    assert m["min_inter_swarm_pair"] is None
    assert m["min_inter_swarm_time_s"] is None
    assert m["violations"] == 0
    json.dumps(m, allow_nan=False)


def test_pair_distances_flags_and_values():
    tr = hand_trajectory()
    pd = pair_distances(tr)
    assert pd.ids == [("uav1", "uav2"), ("uav1", "uav3"), ("uav2", "uav3")]
    assert pd.inter.tolist() == [False, True, True]
    assert pd.distance.shape == (5, 3)
    np.testing.assert_allclose(pd.distance[:4, 1], [30, 13, 12, 18])
    assert math.isnan(pd.distance[4, 1])
    i, j, dmin = pair_minima(tr)
    np.testing.assert_allclose(dmin, [20.0, 12.0, 32.0])
    assert (i.tolist(), j.tolist()) == ([0, 0, 1], [1, 2, 2])


def test_running_metrics_equal_run_metrics_on_hand_trajectory():
    tr = hand_trajectory()
    assert running_metrics_of(tr).snapshot() == run_metrics(tr)


def test_running_metrics_accepts_any_order_and_partial_snapshots():
    tr = hand_trajectory()
    rm = RunningMetrics(
        tr.params, scenario="hand", engine="test", targets=dict(zip(tr.ids, tr.target, strict=True))
    )
    for k in range(3):
        order = [2, 0, 1]
        rm.update(
            float(tr.t[k]),
            [tr.ids[n] for n in order],
            [tr.swarm[n] for n in order],
            tr.position[k, order],
            tr.velocity[k, order],
        )
    snap = rm.snapshot()
    assert snap["steps"] == 2
    assert snap["min_inter_swarm_distance_m"] == pytest.approx(12.0)
    assert snap["min_inter_swarm_pair"] == ["uav1", "uav3"]
    assert snap["violations"] == 2
    assert snap["max_turn_reversals"] == 1
    assert snap["all_arrived"] is False


def gappy_trajectory() -> Trajectory:
    """Two UAVs at 5 m/s along x for 21 samples (dt = 1 s), targets 100 m ahead: uav1 straight, with
    its states of samples 1-2, 5-9 and 15 missing (coasted or lost); uav2 missing its first two
    samples and a detour of 3 m out and back in y at samples 10-12, sample 11 missing."""
    n_t = 21
    t = np.arange(n_t, dtype=float)
    pos = np.zeros((n_t, 2, 3))
    pos[:, 0, 0] = pos[:, 1, 0] = 5.0 * t
    pos[:, 1, 1] = 50.0
    pos[11, 1, 1] = 53.0
    vel = np.zeros_like(pos)
    vel[:, :, 0] = 5.0
    for k in (1, 2, 5, 6, 7, 8, 9, 15):
        pos[k, 0] = vel[k, 0] = math.nan
    for k in (0, 1, 11):
        pos[k, 1] = vel[k, 1] = math.nan
    return Trajectory(
        scenario="gappy",
        engine="test",
        params=Params(),
        t=t,
        ids=["uav1", "uav2"],
        swarm=["A", "B"],
        uav_type=["fixed_wing"] * 2,
        target=np.array([[100.0, 0, 0], [100.0, 50.0, 0]]),
        position=pos,
        velocity=vel,
        arrival_time={"A": None, "B": None},
    )


def test_path_length_and_overhead_bridge_gaps_and_never_go_negative():
    tr = gappy_trajectory()
    m = run_metrics(tr)
    one, two = m["per_uav"]["uav1"], m["per_uav"]["uav2"]
    assert one["path_length_m"] == pytest.approx(100.0)  # the gaps are bridged by their chords
    assert one["path_overhead"] == pytest.approx(0.0, abs=1e-12)
    # uav2: from x = 10 m (its first sample); the chord across its missing sample 11 is straight
    assert two["path_length_m"] == pytest.approx(90.0)
    assert two["path_overhead"] == pytest.approx(0.0, abs=1e-12)
    assert m["max_path_overhead"] >= 0.0
    assert running_metrics_of(tr).snapshot() == m  # the live recorder bridges gaps the same way


def test_path_overhead_is_never_negative_on_randomly_gappy_tracks():
    rng = np.random.default_rng(7)
    tr = gappy_trajectory()
    for _ in range(20):
        pos = tr.position.copy()
        pos[:, :, 1] += np.cumsum(rng.normal(0, 1, size=pos.shape[:2]), axis=0)
        gone = rng.random(pos.shape[:2]) < 0.4
        pos[gone] = math.nan
        vel = np.where(np.isnan(pos), math.nan, tr.velocity)
        noisy = Trajectory(
            **{**{f: getattr(tr, f) for f in tr.__dataclass_fields__}, "position": pos, "velocity": vel}
        )
        m = run_metrics(noisy)
        assert all(u["path_overhead"] is None or u["path_overhead"] >= -1e-12 for u in m["per_uav"].values())
        assert running_metrics_of(noisy).snapshot() == m


@pytest.fixture(scope="module")
def paper1() -> Trajectory:
    return simulate(load_scenario(PAPER[0]))


def test_paper1_metrics_match_the_prototype(paper1: Trajectory):
    m = run_metrics(paper1)
    assert m["min_inter_swarm_distance_m"] == pytest.approx(15.64, abs=0.05)
    assert m["min_inter_swarm_pair"] == ["uav1", "uav4"]
    assert m["min_inter_swarm_time_s"] == pytest.approx(40.2, abs=0.5)
    assert m["min_intra_swarm_distance_m"] >= 19.0
    assert m["violations"] == 0
    assert m["max_turn_rad_per_step"] == pytest.approx(0.05, abs=1e-9)
    assert m["max_speed_deviation_mps"] < 1e-9
    assert m["max_path_overhead"] < 0.01
    assert 40 <= m["max_turn_reversals"] <= 80
    assert m["all_arrived"] is True
    assert m["xi_vel"] == pytest.approx(5.0)
    assert m["fitness"] > 0.99


def test_running_metrics_equal_run_metrics_on_paper1(paper1: Trajectory):
    assert running_metrics_of(paper1).snapshot() == run_metrics(paper1)


@pytest.mark.parametrize("batch", [2, 7, 64])
def test_batched_running_metrics_equal_tick_by_tick(paper1: Trajectory, batch: int):
    """What a recorder that feeds the ticks between two publications at once reports is exactly
    what tick-by-tick feeding reports (swarms leave mid-batch, so batches split there)."""
    assert running_metrics_of(paper1, batch=batch).snapshot() == run_metrics(paper1)


def random_encounter(seed: int = 3) -> Trajectory:
    """Eight UAVs of three swarms on random walks in a 60 m box for 40 s; two leave (NaN) mid-run."""
    rng = np.random.default_rng(seed)
    t = np.arange(81) * 0.5
    pos = np.cumsum(rng.normal(0.0, 2.0, (81, 8, 3)), axis=0) + rng.uniform(-30, 30, (1, 8, 3))
    pos[50:, 2] = np.nan
    pos[30:, 6] = np.nan
    return Trajectory(
        scenario="random",
        engine="test",
        params=Params(),
        t=t,
        ids=[f"uav{k + 1}" for k in range(8)],
        swarm=["A", "B", "A", "C", "B", "A", "C", "B"],
        uav_type=["quadrotor"] * 8,
        target=np.zeros((8, 3)),
        position=pos,
        velocity=np.ones_like(pos),
        arrival_time={"A": None, "B": None, "C": None},
    )


@pytest.mark.parametrize("batch", [1, 7])
def test_running_metrics_of_many_uavs_share_the_pair_distances_and_change_no_bit(
    paper1: Trajectory, batch: int, monkeypatch: pytest.MonkeyPatch
):
    """From `PAIR_PATH_MIN_UAVS` on (here: lowered to 2) the recorder computes a tick's pair
    distances once for the separation and the order parameters: the same bits as the dense path,
    on a flight and on random walks whose UAVs collide and vanish mid-run."""
    walks = random_encounter()
    dense = [running_metrics_of(tr, batch=batch).snapshot() for tr in (paper1, walks)]
    monkeypatch.setattr(running_metrics, "PAIR_PATH_MIN_UAVS", 2)
    shared = [running_metrics_of(tr, batch=batch).snapshot() for tr in (paper1, walks)]
    assert shared == dense and shared[0] == run_metrics(paper1)
    assert dense[1]["violations"] > 0 and dense[1]["xi_col"] > 0  # (close pairs are exercised)


def test_separation_equals_an_independent_oracle_in_any_blocking():
    """analysis.separation against straightforward numpy (tests.helpers), fed whole or in blocks."""
    tr = random_encounter()
    d0 = 25.0
    d, inter = oracle_distances(tr)  # (T, N, N), (N, N)
    upper = np.triu(np.ones(inter.shape, dtype=bool), 1)
    late = tr.t >= INTRA_SETTLE_S
    d_inter = np.where((inter & upper)[None], d, np.nan)
    d_intra = np.where((~inter & upper)[None], d, np.nan)[late]
    below, below_intra = d_inter < d0, d_intra < d0
    pairs = {(tr.ids[i], tr.ids[j]) for i, j in zip(*np.nonzero(below.any(axis=0)), strict=True)}
    whole = trajectory_separation(tr, d0)
    codes = np.unique(tr.swarm, return_inverse=True)[1]
    blocked = Separation(d0)
    for a, b in ((0, 1), (1, 17), (17, 40), (40, 41), (41, 81)):
        blocked.add(tr.t[a:b], tr.position[a:b], codes, tr.ids)
    assert below.sum() > 0 and below_intra.sum() > 0 and 1 < len(pairs) < inter.sum() // 2
    for sep in (whole, blocked):
        assert sep.inter.distance == pytest.approx(min_inter_swarm(tr), abs=1e-12)
        k = np.unravel_index(np.nanargmin(d_inter), d_inter.shape)
        assert (sep.inter.time, sep.inter.pair) == (tr.t[k[0]], (tr.ids[k[1]], tr.ids[k[2]]))
        assert sep.intra.distance == pytest.approx(min_intra_swarm(tr, INTRA_SETTLE_S), abs=1e-12)
        assert sep.violations == below.sum() and sep.violating_pairs == pairs
        assert sep.penalty == pytest.approx(((d0 - d_inter[below]) / d0).sum(), rel=1e-12)
        assert sep.intra_violations == below_intra.sum()
        assert sep.intra_penalty == pytest.approx(((d0 - d_intra[below_intra]) / d0).sum(), rel=1e-12)


def test_running_metrics_memory_does_not_grow_with_the_memberships_of_the_ticks() -> None:
    """A realtime recording whose missing states vary tick by tick: 1,000 distinct memberships."""
    from zenswarm.analysis.running_metrics import MAX_MEMBERSHIPS

    rng = np.random.default_rng(0)
    ids = [f"uav{n}" for n in range(12)]
    rm = RunningMetrics(Params(), labels=["A", "B"])
    seen = set()
    for k in range(1000):
        present = [u for u in ids if rng.random() < 0.7]
        seen.add(tuple(present))
        pos = np.array([[100.0 * n, 0.0, 10.0 + 0.1 * k] for n in range(len(present))])
        rm.update(0.1 * k, present, ["A" if int(u[3:]) < 6 else "B" for u in present], pos, pos * 0 + 5.0)
    assert len(seen) > MAX_MEMBERSHIPS
    assert len(rm._members) <= MAX_MEMBERSHIPS
    assert rm.snapshot()["n_uavs"] == len(ids)
