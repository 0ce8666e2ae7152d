"""The shared table of a process's agents (`zenswarm.agents.table`) gives their decisions bit for
bit: lockstep under range-limited links (timeouts, prediction, broadcast periods, spatial interest,
a lost UAV, swarms that arrive), against the per-message path that equals the engine."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from zenswarm.agents.logic import CommReceiver, NeighbourTable
from zenswarm.agents.memory import fly_in_memory
from zenswarm.agents.table import HeldStates, TickStates
from zenswarm.cells import interest_for
from zenswarm.comm import CommParams
from zenswarm.messages import FUTURE_TICKS, SCHEMA_VERSION, Roster, UavState, vec3
from zenswarm.scenario import Scenario, packaged_scenario

LINKS = {  # (range-limited links with a timeout; one predicts, one broadcasts every other tick)
    "range, timeout": CommParams(range=40.0, timeout=0.3),  # (a peer timing out changes the run)
    "range, timeout, prediction": CommParams(range=100.0, timeout=2.0, prediction="constant_velocity"),
    "range, period 2, timeout": CommParams(range=30.0, period=2, timeout=0.5),
}


def linked(comm: CommParams) -> Scenario:
    return replace(packaged_scenario("paper-4"), comm=comm)


@pytest.mark.parametrize("link", LINKS)
def test_the_shared_table_decides_as_each_agent_does_alone(link: str) -> None:
    sc = linked(LINKS[link])
    alone = fly_in_memory(sc)
    assert np.array_equal(fly_in_memory(sc, table=True), alone, equal_nan=True)
    # the run shows what the table must get right: swarms arrive (rows end in NaN) before t_max
    assert np.isnan(alone[-1]).any()


def test_the_shared_table_holds_with_spatial_interest_and_a_lost_uav() -> None:
    sc = linked(CommParams(range=100.0, timeout=1.0))
    roster = Roster.of(sc)
    cells = lambda: interest_for(100.0, roster.v_bound, sc.params.dt, size=40.0)  # noqa: E731
    lose = {sc.uavs[4].id: 150}
    alone = fly_in_memory(sc, interest=cells, lose=lose)
    assert np.array_equal(fly_in_memory(sc, interest=cells, lose=lose, table=True), alone, equal_nan=True)


def test_a_link_that_draws_fates_has_no_shared_table() -> None:
    with pytest.raises(ValueError, match="range-limited link only"):
        fly_in_memory(linked(CommParams(range=100.0, loss=0.1)), table=True)


@pytest.mark.parametrize("period", [1, 2])
def test_held_states_are_the_receivers_views_through_leaving_forgetting_and_timeouts(period: int) -> None:
    """Random walks of 12 UAVs, 80 ticks, peers leaving and forgotten at random: every view of
    `HeldStates` is `CommReceiver.view`, state by state (positions predicted, ages)."""
    comm = CommParams(range=30.0, timeout=0.35, prediction="constant_velocity", period=period)
    dt, rng = 0.1, np.random.default_rng(7)
    ids = [f"u{n}" for n in range(12)]
    me = "u3"
    receiver, peers = CommReceiver(comm, 0, ids, me, dt), NeighbourTable()
    table = TickStates(ids, {u: ("A" if n % 2 else "B", "quadrotor") for n, u in enumerate(ids)}, None)
    held = HeldStates(len(ids), ids.index(me), comm, dt)
    pos = rng.uniform(-20.0, 20.0, (len(ids), 3))
    for k in range(80):
        vel = rng.normal(0.0, 3.0, (len(ids), 3))
        pos = pos + vel * dt
        states = [
            UavState(
                v=SCHEMA_VERSION, run_id="r", sender=u, seq=k, tick=k, t=k * dt, swarm="A",
                uav_type="quadrotor", pos=vec3(pos[n]), vel=vec3(vel[n]), goal=(0.0, 0.0, 0.0),
            )
            for n, u in enumerate(ids)
        ]  # fmt: skip
        own = states[ids.index(me)]
        receiver.own(own)
        for s in states:
            table.add(s)
            if s.sender != me:
                receiver.receive(s)
        gone = ids[rng.integers(len(ids))]
        if rng.random() < 0.1:
            receiver.forget(gone)
            held.forget(ids.index(gone))
        elif rng.random() < 0.1:
            peers.leave(gone, k)
            held.leave(ids.index(gone), k)
        receiver.deliver_upto(k)
        want = sorted([*receiver.view(k, peers), own], key=lambda s: ids.index(s.sender))
        held.deliver(table.at(k), k, own.pos)
        idx, rows, age, row = held.view(k, own.pos + own.vel + own.goal)
        assert idx[row] == ids.index(me)
        assert [ids[r] for r in idx] == [s.sender for s in want]
        assert rows[:, 0:3].tolist() == [list(s.pos) for s in want]
        assert (age if age is not None else np.zeros(len(idx))).tolist() == [k - s.tick for s in want]


def test_a_state_claiming_a_later_tick_does_not_push_out_the_rows_still_to_be_read() -> None:
    """A UAV's state up to `FUTURE_TICKS` ahead passes an `Inbox`; the tick being decided stays."""
    ids = ["a", "b"]
    table = TickStates(ids, dict.fromkeys(ids, ("A", "quadrotor")), 50.0)

    def state(sender: str, tick: int) -> UavState:
        return UavState(
            v=SCHEMA_VERSION, run_id="r", sender=sender, seq=tick, tick=tick, t=tick * 0.1, swarm="A",
            uav_type="quadrotor", pos=(60.0, -10.0, 5.0), vel=(1.0, 0.0, 0.0), goal=(0.0, 0.0, 0.0),
        )  # fmt: skip

    table.add(state("a", 10))
    table.add(state("b", 10))
    table.add(state("b", 10 + FUTURE_TICKS))
    assert table.count(10, me=0) == 1
    assert table.count(10, me=0, cells=frozenset({(1, -1)})) == 1
    assert table.count(10, me=0, cells=frozenset({(0, 0)})) == 0
