"""The communication model (zenswarm/comm.py) on both runtimes.

* perfect links are today's path, and the per-receiver view path with links that lose nothing is
  bit-equal to it (engine and UAV logic);
* a delay d delivers each state exactly rint(d/dt) ticks late, seen from a UAV's logic;
* loss, distance-dependent loss and range drop messages at the rates of their formulas (4σ
  binomial bounds); jitter and noise have their distributions; draws do not depend on the batch;
* engine and `fly_in_memory` are bit-equal under every condition at once (paper-4, quadrotors),
  and engine and a real lockstep launch are bit-equal under delay, jitter, loss and noise;
* the seed matters; bad conditions are one-line errors naming the field.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import msgspec
import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from zenswarm.agents.logic import Snapshot, UavLogic
from zenswarm.agents.memory import fly_in_memory
from zenswarm.cli import main as cli_main
from zenswarm.comm import CommParams, gaussians, loss_probability, transmit, uniforms
from zenswarm.engine import Engine, simulate
from zenswarm.messages import Tick
from zenswarm.scenario import Scenario, ScenarioError, packaged_scenario, parse_scenario

EVERYTHING = CommParams(
    delay=0.5,
    delay_jitter=0.3,
    loss=0.1,
    loss_ratio=0.3,
    loss_distance=100.0,
    range=150.0,
    noise=0.5,
    velocity_noise=0.1,
    period=2,
    prediction="constant_velocity",
    timeout=3.0,
)
"""Every condition at once (range 150 m: in paper-4 some peers are out of reach at first)."""


def shortened(sc: Scenario, t_max: float) -> Scenario:
    return replace(sc, params=msgspec.structs.replace(sc.params, t_max=t_max))


def as_quadrotors(sc: Scenario) -> Scenario:
    return replace(sc, uavs=tuple(replace(u, uav_type="quadrotor") for u in sc.uavs))


def test_perfect_links_keep_todays_path_and_lossless_views_equal_it() -> None:
    sc = packaged_scenario("paper-4")
    assert CommParams().perfect
    assert Engine(sc)._views is None  # the fast path
    assert UavLogic(sc.uavs[0], sc.params, "r").receiver is None
    plain = simulate(sc)
    # range 1e9 m: every state still reaches every peer at once and exactly, through the views
    lossless = sc.with_comm(CommParams(range=1e9), 3)
    assert Engine(lossless)._views is not None
    viewed = simulate(lossless)
    assert np.array_equal(viewed.position, plain.position, equal_nan=True)
    assert viewed.arrival_time == plain.arrival_time
    assert np.array_equal(fly_in_memory(lossless), plain.position, equal_nan=True)


def test_a_state_is_as_old_as_its_ticks_in_both_runtimes_and_fresh_under_perfect_links(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Fleet.age: 0 (None) under perfect links; else (tick − sending tick)·dt per peer row, 0 for
    the own row, the same in the engine's views and in every UAV's logic."""
    sc = shortened(packaged_scenario("paper-4"), 6.0)
    seen: dict[tuple[str, int], list[float]] = {}
    original = UavLogic.snapshot

    def spy(self: UavLogic, tick: Tick) -> Snapshot:
        snap = original(self, tick)
        ages = [0.0] * len(snap.states) if snap.age is None else [a * sc.params.dt for a in snap.age]
        assert ages[snap.row] == 0.0
        seen[(self.me.id, tick.tick)] = ages
        return snap

    monkeypatch.setattr(UavLogic, "snapshot", spy)
    fly_in_memory(sc)
    assert seen and all(not any(a) for a in seen.values())  # perfect links: every state fresh
    seen.clear()
    late = sc.with_comm(CommParams(delay=0.5, delay_jitter=0.3, loss=0.3), 5)
    fly_in_memory(late)
    engine = Engine(late)
    ids = [u.id for u in late.uavs]
    while not engine.done:
        blocks = engine._blocks
        assert blocks is not None
        assert not blocks.age[blocks.own_row].any()
        for a, receiver in enumerate(blocks.receiver.tolist()):
            rows = blocks.block == a
            assert blocks.age[rows].tolist() == seen[(ids[receiver], engine.step_count + 1)]
        engine.step()
    assert max(max(a) for a in seen.values()) >= 0.5


def decided_from(sc: Scenario, monkeypatch: pytest.MonkeyPatch) -> dict[str, list[tuple[int, list[int]]]]:
    """Per UAV: (decision tick, sending ticks of the peer states it decided from), in memory."""
    seen: dict[str, list[tuple[int, list[int]]]] = {}
    original = UavLogic.snapshot

    def spy(self: UavLogic, tick: Tick) -> Snapshot:
        snap = original(self, tick)
        peers = [s.tick for n, s in enumerate(snap.states) if n != snap.row]
        seen.setdefault(self.me.id, []).append((tick.tick, peers))
        return snap

    monkeypatch.setattr(UavLogic, "snapshot", spy)
    fly_in_memory(sc)
    return seen


@pytest.mark.parametrize(("delay", "late"), [(0.5, 5), (0.26, 3), (1.0, 10)])
def test_a_delay_delivers_each_state_exactly_rint_d_over_dt_ticks_late(
    delay: float, late: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    sc = packaged_scenario("paper-4")
    sc = replace(sc, params=msgspec.structs.replace(sc.params, t_max=6.0)).with_comm(
        CommParams(delay=delay), 0
    )
    assert round(delay / sc.params.dt) == late
    seen = decided_from(sc, monkeypatch)
    assert len(seen) == len(sc.uavs)
    for decisions in seen.values():
        for tick, peers in decisions:
            k = tick - 1  # the decision of tick k+1 uses what reached us by tick k
            assert peers == ([k - late] * (len(sc.uavs) - 1) if k >= late else []), (tick, peers)


def test_the_broadcast_period_holds_each_state_until_the_next() -> None:
    sc = packaged_scenario("paper-4")
    sc = shortened(sc, 3.0).with_comm(CommParams(period=4), 0)
    logic = {u.id: UavLogic(u, sc.params, "r", sc.comm, 0, sc.ids) for u in sc.uavs}
    me = logic[sc.ids[0]]
    assert me.receiver is not None
    for tick in range(10):
        for u in sc.uavs[1:]:
            me.peer_state(msgspec.structs.replace(logic[u.id].state, tick=tick))
        me.receiver.own(msgspec.structs.replace(me.state, tick=tick))
        me.receiver.deliver_upto(tick)
        assert {s.tick for s in me.receiver.view(tick, me.peers)} == {tick - tick % 4}


N_MESSAGES = 200_000


def binomial_ok(dropped: int, n: int, p: float) -> bool:
    """`dropped` of `n` within 4σ of n·p (σ² = n·p·(1−p))."""
    return abs(dropped - n * p) <= 4 * math.sqrt(n * p * (1 - p)) + 1e-9


def messages(n: int, distance: np.ndarray) -> dict[str, np.ndarray]:
    sender = np.arange(n) % 7
    return {
        "sender": sender,
        "receiver": (sender + 1 + np.arange(n) // 7 % 5) % 9,
        "tick": np.arange(n) // 35,
        "sender_pos": np.stack([distance, np.zeros(n), np.zeros(n)], axis=1),
        "sender_vel": np.tile([5.0, 0.0, 0.0], (n, 1)),
        "receiver_pos": np.zeros((n, 3)),
    }


def test_loss_drops_messages_at_its_rate_and_the_distance_loss_follows_its_formula() -> None:
    rng = np.random.default_rng(0)  # only to place the messages; the draws are comm's
    d = rng.uniform(0.0, 200.0, N_MESSAGES)
    m = messages(N_MESSAGES, d)
    plain = transmit(CommParams(loss=0.3), 11, 0.1, **m)
    dropped = int(np.count_nonzero(~plain.received))
    assert binomial_ok(dropped, N_MESSAGES, 0.3), dropped / N_MESSAGES
    comm = CommParams(loss=0.1, loss_ratio=0.5, loss_distance=100.0)
    sent = transmit(comm, 11, 0.1, **m)
    rates = []
    for lo in range(0, 200, 20):  # p = 1 − 0.9·(1 − min(1, 0.5·(d/100)²)) per 20 m band
        band = (d >= lo) & (d < lo + 20)
        p = float(loss_probability(comm, d[band]).mean())
        n = int(np.count_nonzero(band))
        lost = int(np.count_nonzero(~sent.received[band]))
        rates.append((lo, lost / n, p))
        assert binomial_ok(lost, n, p), (lo, lost / n, p)
    assert loss_probability(comm, np.array([0.0, 100.0, 141.5, 300.0])).tolist() == pytest.approx(
        [0.1, 1 - 0.9 * 0.5, 1.0, 1.0]
    )
    print("loss 0.3:", dropped / N_MESSAGES, "bands (m, measured, formula):", rates)


def test_range_drops_exactly_the_messages_beyond_it() -> None:
    d = np.linspace(0.0, 200.0, 20_001)
    sent = transmit(CommParams(range=100.0), 5, 0.1, **messages(len(d), d))
    assert np.array_equal(sent.received, d <= 100.0)


def test_jitter_is_uniform_noise_is_gaussian_and_draws_ignore_the_batch() -> None:
    d = np.full(N_MESSAGES, 10.0)
    m = messages(N_MESSAGES, d)
    comm = CommParams(delay=1.0, delay_jitter=0.5, noise=2.0, velocity_noise=0.5)
    sent = transmit(comm, 2, 0.1, **m)
    late = sent.arrival_tick - m["tick"]
    assert late.min() == 5
    assert late.max() == 15
    assert abs(late.mean() - 10.0) < 0.05
    err = sent.pos - m["sender_pos"]
    assert np.abs(err.mean(axis=0)).max() < 4 * 2.0 / math.sqrt(N_MESSAGES)
    assert np.abs(err.std(axis=0) / 2.0 - 1).max() < 0.01
    assert np.abs((sent.vel - m["sender_vel"]).std(axis=0) / 0.5 - 1).max() < 0.01
    # a message's fate is a function of its keys: any sub-batch gets the same
    part = slice(1234, 1241)
    alone = transmit(comm, 2, 0.1, **{k: v[part] for k, v in m.items()})
    assert np.array_equal(alone.pos, sent.pos[part])
    assert np.array_equal(alone.arrival_tick, sent.arrival_tick[part])
    u = uniforms(9, np.arange(6), 1, 7, 3)
    assert uniforms(9, np.array([5]), 1, 7, 3)[0] == u[5]
    z = gaussians(9, np.arange(N_MESSAGES) % 9, 0, np.arange(N_MESSAGES), 16)
    assert abs(z.mean()) < 0.01
    assert abs(z.var() - 1) < 0.01
    assert z.min() >= -6
    assert z.max() < 6


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["paper-4", "paper-1-quadrotors", "paper-4-vo", "paper-1-quadrotors-vo"])
def test_engine_and_every_uav_logic_are_bit_equal_under_every_condition(variant: str) -> None:
    """`-vo`: the default rule, which reads the age of each state (`Fleet.age`)."""
    name = variant.removesuffix("-vo")
    base = packaged_scenario(name.removesuffix("-quadrotors"))
    if name.endswith("quadrotors"):
        base = as_quadrotors(base)
    if variant.endswith("-vo"):
        base = base.with_params(base.params.with_overrides({"avoidance": "vo"}, source="test"))
    sc = base.with_comm(EVERYTHING, 17)
    engine = simulate(sc)
    memory = fly_in_memory(sc)
    assert np.array_equal(engine.position, memory, equal_nan=True)
    plain = simulate(base).position
    assert not np.array_equal(engine.position[: len(plain)], plain[: len(engine.position)], equal_nan=True)


@pytest.mark.parametrize(
    "comm",
    [
        CommParams(range=80.0, prediction="constant_velocity", timeout=3.0),
        CommParams(range=80.0, period=3, prediction="constant_velocity"),
        CommParams(range=80.0),
    ],
)
def test_links_limited_by_range_alone_take_the_exact_path_and_equal_the_engine(comm: CommParams) -> None:
    """Without loss, delay or noise a UAV skips the draws (`CommReceiver.exact`): a state arrives
    at once and unchanged if it is within range; held states of peers out of range age, are
    predicted and time out as on the general path."""
    from zenswarm.agents.logic import UavLogic

    sc = shortened(packaged_scenario("paper-4"), 60.0).with_comm(comm, 5)
    logic = UavLogic(sc.uavs[0], sc.params, "r", sc.comm, sc.comm_seed, sc.ids)
    assert logic.receiver is not None and logic.receiver.exact
    engine = simulate(sc)
    assert np.array_equal(engine.position, fly_in_memory(sc), equal_nan=True)
    plain = simulate(shortened(packaged_scenario("paper-4"), 60.0)).position
    assert not np.array_equal(engine.position, plain, equal_nan=True)  # the range mattered


def test_a_different_seed_gives_a_different_trajectory_and_the_same_seed_the_same() -> None:
    sc = packaged_scenario("paper-4")
    sc = shortened(sc, 60.0)
    comm = CommParams(loss=0.2, noise=0.5)
    a = simulate(sc.with_comm(comm, 1)).position
    assert np.array_equal(a, simulate(sc.with_comm(comm, 1)).position, equal_nan=True)
    assert not np.array_equal(a, simulate(sc.with_comm(comm, 2)).position, equal_nan=True)


SCENE = """
name = "x"
{comm}
[[swarm]]
label = "A"
target = [100.0, 0.0, 0.0]
[[swarm.uav]]
id = "u1"
position = [0.0, 0.0, 0.0]
velocity = [5.0, 0.0, 0.0]
"""


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[comm]\ndelay = -1.0", "x.toml: field `comm.delay`: Expected a finite `float` >= 0.0"),
        ("[comm]\nloss = 1.5", "x.toml: field `comm.loss`: Expected a finite `float` <= 1.0"),
        ("[comm]\nperiod = 0", "x.toml: field `comm.period`: Expected `int` >= 1"),
        ("[comm]\nprediction = 'kalman'", "x.toml: field `comm.prediction`: Invalid enum value 'kalman'"),
        (
            "[comm]\nloss_ratio = 0.5",
            "x.toml: field `comm`: `loss_distance` is required when `loss_ratio` > 0",
        ),
        ("[comm]\ndelay = inf", "x.toml: field `comm.delay`: Expected a finite `float` <= 1000000.0"),
        ("[comm]\nnoise = 1e308", "x.toml: field `comm.noise`: Expected a finite `float` <= 1000000.0"),
    ],
)
def test_bad_conditions_in_a_scenario_file_are_one_line_errors(table: str, message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(SCENE.format(comm=table), source="x.toml")
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(message), text


def test_flags_win_over_the_file_bad_flags_are_one_line_errors_and_metrics_say_the_conditions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = tmp_path / "x.toml"
    scene.write_text(SCENE.format(comm="seed = 5\n[comm]\ndelay = 1.0\nloss = 0.5"))
    out = tmp_path / "run"
    assert cli_main(["simulate", str(scene), "--no-plots", "--out", str(out), "--loss", "0.25"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["seed"] == 5
    assert metrics["comm"]["delay"] == 1.0
    assert metrics["comm"]["loss"] == 0.25
    assert "links delay=1.0, loss=0.25" in capsys.readouterr().out
    assert cli_main(["simulate", str(scene), "--no-plots", "--out", str(out), "--loss", "1.5"]) == 2
    assert capsys.readouterr().err == "zenswarm: error: --loss: Expected a finite `float` <= 1.0\n"
    assert cli_main(["simulate", str(scene), "--no-plots", "--out", str(out), "--delay", "-1"]) == 2
    assert capsys.readouterr().err == "zenswarm: error: --delay: Expected a finite `float` >= 0.0\n"


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_real_lockstep_launch_equals_the_engine_under_delay_jitter_loss_and_noise(tmp_path: Path) -> None:
    from zenswarm.analysis.outputs import read_trajectory
    from zenswarm.scenario import load_scenario

    flags = ["--delay", "0.5", "--delay-jitter", "0.3", "--loss", "0.2", "--noise", "0.5", "--seed", "23"]
    scenario_file = ROOT / "scenarios" / "paper-4.toml"
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scenario_file), "--out", str(tmp_path)]
    result = subprocess.run(
        [*cmd, "--no-plots", *flags], env=child_env(), capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr
    assert "links delay=0.5, delay_jitter=0.3, loss=0.2, noise=0.5, seed 23" in result.stdout
    comm = CommParams(delay=0.5, delay_jitter=0.3, loss=0.2, noise=0.5)
    engine = simulate(load_scenario(scenario_file).with_comm(comm, 23))
    got = read_trajectory(tmp_path / "trajectory.npz")
    assert got.position.shape == engine.position.shape
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    assert got.arrival_time == engine.arrival_time
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["seed"] == 23
    assert metrics["comm"]["loss"] == 0.2
    print(result.stdout.strip().splitlines()[-2])
