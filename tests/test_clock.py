"""The clock's pure state machines (lockstep barrier, realtime lag reports)."""

from __future__ import annotations

from zenswarm.sim_clock.clock import Advance, Finish, Lockstep, Realtime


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
