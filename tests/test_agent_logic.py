"""The UAV's pure logic, driven in one process: its decisions equal the engine's, bit for bit."""

from __future__ import annotations

import collections

import msgspec
import numpy as np
import pytest

from zenswarm.agents.logic import NeighbourTable, UavLogic
from zenswarm.agents.memory import fly_in_memory
from zenswarm.comm import CommParams
from zenswarm.engine import simulate
from zenswarm.messages import SCHEMA_VERSION, Start, Tick, UavState
from zenswarm.scenario import load_scenario

RUN = "t"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-1", "paper-4"])
def test_in_memory_agents_equal_the_engine_bit_for_bit(name: str) -> None:
    scenario = load_scenario(f"scenarios/{name}.toml")
    expected = simulate(scenario).position
    got = fly_in_memory(scenario)
    assert got.shape == expected.shape
    assert np.array_equal(got, expected, equal_nan=True)


def test_realtime_mode_with_complete_snapshots_equals_lockstep() -> None:
    scenario = load_scenario("scenarios/t1.toml")
    assert np.array_equal(fly_in_memory(scenario, "realtime"), fly_in_memory(scenario), equal_nan=True)


def _state(uav: str, tick: int, x: float = 0.0) -> UavState:
    return UavState(
        v=SCHEMA_VERSION,
        run_id=RUN,
        sender=uav,
        seq=tick,
        tick=tick,
        t=tick * 0.1,
        swarm="A",
        uav_type="fixed_wing",
        pos=(x, 0.0, 0.0),
        vel=(5.0, 0.0, 0.0),
        goal=(1.0, 0.0, 0.0),
    )


def test_neighbour_table_keeps_a_left_peers_last_state() -> None:
    t = NeighbourTable()
    t.add(_state("b", 4))
    t.leave("b", 5)  # announced while stepping to 5: its tick-4 state is still in the tick-4 fleet
    t.add(_state("b", 5))  # a late/forged state after leaving is ignored
    assert [s.tick for s in t.at(4)] == [4]
    assert t.at(5) == []
    assert t.latest_upto(5) == []  # not live at tick 5 any more


def test_neighbour_table_prunes_old_ticks_but_keeps_the_newest() -> None:
    t = NeighbourTable()
    for k in range(5):
        t.add(_state("b", k))
    t.add(_state("c", 1))
    t.prune(3)
    assert [s.tick for s in t.latest_upto(10)] == [4, 1]
    assert [s.tick for s in t.at(3)] == [3]


def test_realtime_dead_reckons_stale_peers_and_counts_them() -> None:
    scenario = load_scenario("scenarios/t1.toml")
    me = scenario.uavs[0]
    lg = UavLogic(me, scenario.params, RUN)
    peer = scenario.uavs[1]
    lg.start(
        Start(
            v=1,
            run_id=RUN,
            sender="clock",
            seq=0,
            tick=0,
            t=0.0,
            mode="realtime",
            dt=0.1,
            t_max=120.0,
            uavs=scenario.ids,
            period=0.01,
        )
    )
    stale = UavState(
        v=1,
        run_id=RUN,
        sender=peer.id,
        seq=0,
        tick=0,
        t=0.0,
        swarm=peer.swarm,
        uav_type=peer.uav_type,
        pos=peer.position,
        vel=peer.velocity,
        goal=peer.target,
    )
    lg.peer_state(stale)
    lg.state = UavState(**{**{f: getattr(lg.state, f) for f in lg.state.__struct_fields__}, "tick": 2})
    tick = Tick(v=1, run_id=RUN, sender="clock", seq=2, tick=3, t=0.3, mode="realtime", n_states=1)
    assert not lg.ready(tick)  # the peer has no tick-2 state
    snap = lg.snapshot(tick)
    moved = next(s for s in snap.states if s.sender == peer.id)
    assert moved.pos[0] == pytest.approx(peer.position[0] + peer.velocity[0] * 0.2)
    assert lg.stale_total == 1
    assert lg.stale_ages == {2: 1}  # its tick-0 state stood in for tick 2
    lg.stale_total, lg.stale_ages = 0, collections.Counter()
    lg.step(tick)  # a decision on that dead-reckoned state
    assert (lg.decisions, lg.stale_decisions, lg.stale_ages) == (1, 1, {2: 1})
    lg.peer_state(msgspec.structs.replace(stale, seq=1, tick=3, t=0.3))
    lg.step(Tick(v=1, run_id=RUN, sender="clock", seq=3, tick=4, t=0.4, mode="realtime", n_states=2))
    assert (lg.decisions, lg.stale_decisions, lg.stale_ages) == (2, 1, {2: 1})  # fresh: not stale


@pytest.mark.slow
def test_skipping_arrival_tests_that_cannot_succeed_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """A UAV tests for arrivals only when one is possible (the engine's speed bound), and again at
    once when the fleet loses a member, whose centroid then jumps. Losing uav5 three ticks before
    its swarm arrives moves the arrival; a bound kept across the loss missed that (found by search)."""
    scenario = load_scenario("scenarios/paper-4.toml")
    lose = {"uav5": 1546}
    skipping = fly_in_memory(scenario, lose=lose)
    monkeypatch.setattr(UavLogic, "_arrival_possible", lambda self, tick, senders, age: tick.tick > 1)
    every_tick = fly_in_memory(scenario, lose=lose)
    assert skipping.shape == every_tick.shape
    assert np.array_equal(skipping, every_tick, equal_nan=True)


@pytest.mark.slow
def test_under_a_range_only_link_arrival_tests_are_skipped_only_on_fresh_fleets(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A range-only link delivers true states at once, so a fleet of fresh ones is the true fleet
    and the speed bound holds for it; a fleet with a held (older) state of a peer gone out of
    range is tested every tick, and gives no bound. Skipping changes nothing, and does skip."""
    scenario = load_scenario("scenarios/paper-4.toml").with_comm(CommParams(range=60.0), 0)
    calls: collections.Counter[str] = collections.Counter()
    possible = UavLogic._arrival_possible

    def counting(self: UavLogic, tick: Tick, senders: tuple[str, ...], age: tuple[int, ...] | None) -> bool:
        out = possible(self, tick, senders, age)
        calls["all"] += 1
        calls["fresh"] += age is None
        calls["fresh, tested"] += age is None and out
        calls["held, skipped"] += age is not None and not out
        return out

    monkeypatch.setattr(UavLogic, "_arrival_possible", counting)
    skipping = fly_in_memory(scenario)
    assert 0 < calls["fresh"] < calls["all"]  # peers did go out of range
    assert calls["held, skipped"] == 0
    assert calls["fresh, tested"] < calls["fresh"] / 10  # on fresh fleets, nearly every test is skipped
    monkeypatch.setattr(UavLogic, "_arrival_possible", lambda self, tick, senders, age: tick.tick > 1)
    every_tick = fly_in_memory(scenario)
    assert np.array_equal(skipping, every_tick, equal_nan=True)
    assert np.array_equal(skipping, simulate(scenario).position, equal_nan=True)


def test_a_timed_out_peer_state_is_forgotten_not_held() -> None:
    """A state older than the link's timeout leaves the view and the receiver (only a fresher one
    can come back), so a peer that left range costs nothing after it; what is viewed is unchanged."""
    from zenswarm.agents.logic import CommReceiver

    rx = CommReceiver(CommParams(range=100.0, timeout=0.5), 0, ["a", "b"], "a", 0.1)
    rx.own(_state("a", 0))
    rx.receive(_state("b", 0, x=10.0))
    rx.deliver_upto(0)
    table = NeighbourTable()
    table.add(_state("b", 0, x=10.0))
    assert [s.sender for s in rx.view(5, table)] == ["b"]  # 0.5 s old: still held
    assert rx.view(6, table) == [] and rx.held == {}  # 0.6 s: timed out for good
