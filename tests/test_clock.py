"""The clock's pure state machines (lockstep barrier, realtime lag reports)."""

from __future__ import annotations

from zenswarm.sim_clock.clock import Advance, Finish, Lockstep, Realtime, recorder_lag_ticks


def test_lockstep_waits_for_every_live_uav() -> None:
    c = Lockstep(["a", "b", "c"], total=10)
    assert c.poll() is None  # tick 0: nobody published yet
    c.on_state("a", 0)
    c.on_state("b", 0)
    assert c.poll() is None
    assert c.waiting_for == {"c"}
    c.on_state("c", 0)
    assert c.poll() == Advance(1, 3)
    assert c.poll() is None  # the new tick needs new states


def test_lockstep_ignores_duplicates_wrong_ticks_and_strangers() -> None:
    c = Lockstep(["a", "b"], total=10)
    c.on_state("a", 0)
    c.on_state("a", 0)
    c.on_state("b", 3)  # not the current tick
    c.on_state("zed", 0)  # not a member
    assert c.poll() is None
    c.on_state("b", 0)
    assert c.poll() == Advance(1, 2)


def test_lockstep_left_uav_leaves_the_wait_set() -> None:
    c = Lockstep(["a", "b", "c"], total=10)
    for u in "abc":
        c.on_state(u, 0)
    assert c.poll() == Advance(1, 3)
    c.on_state("a", 1)
    c.on_left("b", 1)  # its swarm arrived
    c.on_state("c", 1)
    assert c.poll() == Advance(2, 2)
    assert c.left == {"b": 1}


def test_lockstep_lost_uav_is_removed_and_can_complete_the_tick() -> None:
    c = Lockstep(["a", "b"], total=10)
    c.on_state("a", 0)
    assert c.poll() is None
    assert c.on_lost("b") is True
    assert c.on_lost("b") is False  # reported once
    assert c.poll() == Advance(1, 1)
    assert c.lost == {"b": 0}


def test_lockstep_finishes_when_all_left() -> None:
    c = Lockstep(["a"], total=10)
    c.on_state("a", 0)
    assert c.poll() == Advance(1, 1)
    c.on_left("a", 1)
    assert c.poll() == Finish(1, "all_left")
    assert c.poll() is None


def test_lockstep_finishes_at_t_max_after_the_last_tick_is_complete() -> None:
    c = Lockstep(["a"], total=2)
    for k in range(3):
        c.on_state("a", k)
        action = c.poll()
        assert action == (Advance(k + 1, 1) if k < 2 else Finish(2, "t_max"))


def test_lockstep_keeps_within_its_lag_of_the_recorder_and_finishes_only_once_it_caught_up() -> None:
    c = Lockstep(["a"], total=5, recorder_lag=2)
    ticks = []
    for k in range(6):
        c.on_state("a", k)
        action = c.poll()
        if action is None:
            break
        ticks.append(action)
    assert ticks == [Advance(1, 1), Advance(2, 1)] and c.held_by_recorder  # nothing recorded yet
    c.on_recorded(0)
    assert c.poll() == Advance(3, 1)
    c.on_recorded(-5)  # an older report changes nothing
    c.on_state("a", 3)
    assert c.poll() is None
    c.on_recorded(2)
    assert c.poll() == Advance(4, 1)
    c.on_state("a", 4)
    assert c.poll() == Advance(5, 1)
    c.on_state("a", 5)
    assert c.poll() is None  # t_max reached, but the recorder is 3 ticks behind
    c.on_recorded(3)
    assert c.poll() == Finish(5, "t_max")


def test_lockstep_without_a_recorder_lag_never_waits_for_one() -> None:
    c = Lockstep(["a"], total=100)
    for k in range(50):
        c.on_state("a", k)
        assert c.poll() == Advance(k + 1, 1)
    assert not c.held_by_recorder


def test_the_recorder_lag_bounds_the_states_in_flight_and_is_never_below_a_few_reports() -> None:
    assert recorder_lag_ticks(9) == 455 and recorder_lag_ticks(100) == 40
    assert recorder_lag_ticks(1000) == recorder_lag_ticks(100_000) == 8


def test_realtime_reports_laggards_and_counts_misses() -> None:
    c = Realtime(["a", "b"], total=3)
    c.on_state("a", 0)
    c.on_state("b", 0)
    assert c.advance() == Advance(1, 2, ())
    c.on_state("a", 1)
    assert c.advance() == Advance(2, 1, ("b",))
    assert c.advance() == Advance(3, 0, ("a", "b"))
    assert c.misses == {"a": 1, "b": 2}
    assert c.missed == 2  # ticks 2 and 3: a missed tick counts once however many UAVs were late
    assert c.advance() == Finish(3, "t_max")
    assert c.missed <= c.tick


def test_realtime_finishes_when_all_left() -> None:
    c = Realtime(["a"], total=100)
    c.on_left("a", 0)
    assert c.advance() == Finish(0, "all_left")
