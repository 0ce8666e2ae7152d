"""`Inbox` with the run's roster: every rule that binds a message to a role and to the run, each drop
counted by reason, and memory bounded whatever arrives."""

from __future__ import annotations

import dataclasses
import math

import msgspec
import pytest

from zenswarm import keys
from zenswarm.messages import (
    FUTURE_TICKS,
    PAST_TICKS,
    SCHEMA_VERSION,
    Inbox,
    Joined,
    Left,
    Lost,
    Member,
    Message,
    Metrics,
    Roster,
    Start,
    Stop,
    Tick,
    UavState,
    encode,
)

RUN = "run-h"
DT = 0.1
ROSTER = Roster(
    {
        "uav1": Member("A", "fixed_wing", (1000.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        "uav2": Member("B", "quadrotor", (0.0, 0.0, 0.0), (1000.0, 0.0, 0.0)),
    },
    DT,
    7.5,
)


def head(sender: str, tick: int) -> dict[str, object]:
    return {"v": SCHEMA_VERSION, "run_id": RUN, "sender": sender, "seq": 0, "tick": tick, "t": tick * DT}


def state(
    uav: str = "uav1", tick: int = 0, pos: tuple[float, float, float] | None = None, **over: object
) -> UavState:
    m = ROSTER.members.get(uav, ROSTER.members["uav1"])
    x = 5.0 * DT * tick if m.start[0] == 0.0 else 1000.0 - 5.0 * DT * tick
    fields: dict[str, object] = {
        **head(uav, tick),
        "swarm": m.swarm,
        "uav_type": m.uav_type,
        "pos": pos if pos is not None else (x, 0.0, 0.0),
        "vel": (5.0, 0.0, 0.0),
        "goal": m.goal,
    }
    fields.update(over)
    return UavState(**fields)  # type: ignore[arg-type]


def skey(uav: str = "uav1", swarm: str | None = None) -> str:
    return keys.state(RUN, swarm or ROSTER.members.get(uav, ROSTER.members["uav1"]).swarm, uav)


START = Start(**head("clock", 0), mode="lockstep", dt=DT, t_max=10.0, uavs=["uav1", "uav2"], period=0.0)  # type: ignore[arg-type]
CLOCK_CONTROL = keys.control(RUN, "clock", "clock")


def tick(k: int, **over: object) -> Tick:
    fields: dict[str, object] = {**head("clock", k), "mode": "lockstep", "n_states": 2}
    fields.update(over)
    return Tick(**fields)  # type: ignore[arg-type]


def started(upto: int = 0) -> Inbox:
    """A roster inbox after Start and the ticks 1..upto (with both UAVs' states up to upto-1)."""
    inbox = Inbox(RUN, ROSTER)
    assert inbox.accept(CLOCK_CONTROL, encode(START)) is not None
    for k in range(upto + 1):
        if k:
            assert inbox.accept(keys.tick(RUN), encode(tick(k))) is not None
        for u in ("uav1", "uav2"):
            assert inbox.accept(skey(u), encode(state(u, k))) is not None, inbox.rejected
    assert inbox.n_rejected == 0
    return inbox


def drops(inbox: Inbox, key: str, msg: object, reason: str) -> None:
    before = inbox.rejected[reason]
    assert inbox.accept(key, encode(msg)) is None  # type: ignore[arg-type]
    assert inbox.rejected[reason] == before + 1, dict(inbox.rejected)


# -- roles ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("roster", [None, ROSTER])
def test_control_only_from_the_clock_left_and_joined_only_from_the_uav_metrics_only_from_the_recorder(
    roster: Roster | None,
) -> None:
    inbox = Inbox(RUN, roster)
    own = keys.control(RUN, "uav", "uav1")
    drops(inbox, own, Stop(**head("uav1", 3), reason="t_max"), "wrong_type")  # a UAV's Stop  # type: ignore[arg-type]
    drops(inbox, keys.control(RUN, "clock", "uav1"), Stop(**head("uav1", 3), reason="x"), "wrong_role")  # type: ignore[arg-type]
    drops(inbox, keys.control(RUN, "launcher", "clock"), Stop(**head("clock", 3), reason="x"), "wrong_role")  # type: ignore[arg-type]
    drops(
        inbox,
        keys.control(RUN, "recorder", "uav1"),
        Left(**head("uav1", 1), swarm="A", reason="arrived"),
        "wrong_role",
    )  # type: ignore[arg-type]
    drops(inbox, CLOCK_CONTROL, Left(**head("clock", 1), swarm="A", reason="arrived"), "wrong_type")  # type: ignore[arg-type]
    drops(inbox, own, Left(**head("uav2", 1), swarm="B", reason="arrived"), "sender_mismatch")  # type: ignore[arg-type]
    drops(
        inbox,
        f"{keys.run_root(RUN)}/control/x/clock/clock",
        Stop(**head("clock", 3), reason="x"),
        "unknown_key",
    )  # type: ignore[arg-type]
    m = Metrics(
        **head("uav1", 1), n_live=2, min_inter_swarm_m=None, min_intra_swarm_m=None, gaps=0, rejected=0
    )  # type: ignore[arg-type]
    drops(inbox, keys.metrics(RUN, "uav1"), m, "wrong_role")
    assert inbox.accept(own, encode(Joined(**head("uav1", 0), swarm="A"))) is not None  # type: ignore[arg-type]
    assert inbox.accept(CLOCK_CONTROL, encode(START)) is not None


def test_a_tick_from_anyone_but_the_clock_is_dropped() -> None:
    drops(Inbox(RUN, ROSTER), keys.tick(RUN), tick(1, sender="uav1"), "sender_mismatch")


# -- roster ---------------------------------------------------------------------------------------
def test_states_only_from_the_roster_with_the_scenarios_swarm_type_and_goal() -> None:
    inbox = started()
    drops(inbox, keys.state(RUN, "A", "ghost"), state("ghost", 0, sender="ghost"), "unknown_sender")
    drops(inbox, keys.state(RUN, "Z", "uav1"), state("uav1", 0, swarm="Z"), "wrong_member")
    drops(inbox, skey("uav1"), state("uav1", 1, uav_type="quadrotor"), "wrong_member")
    drops(inbox, skey("uav1"), state("uav1", 1, goal=(0.0, 0.0, 0.0)), "wrong_member")
    drops(inbox, keys.control(RUN, "uav", "ghost"), Joined(**head("ghost", 0), swarm="A"), "unknown_sender")  # type: ignore[arg-type]
    drops(
        inbox,
        keys.control(RUN, "uav", "uav1"),
        Left(**head("uav1", 0), swarm="B", reason="x"),
        "wrong_member",
    )  # type: ignore[arg-type]
    drops(inbox, CLOCK_CONTROL, Lost(**head("clock", 0), uav_id="ghost", reason="x"), "unknown_sender")  # type: ignore[arg-type]


def test_the_start_narrows_the_roster_and_may_not_widen_it() -> None:
    inbox = Inbox(RUN, ROSTER)
    drops(
        inbox,
        CLOCK_CONTROL,
        Start(**head("clock", 0), mode="lockstep", dt=DT, t_max=1.0, uavs=["uav1", "x"], period=0.0),
        "bad_start",
    )  # type: ignore[arg-type]
    drops(
        inbox,
        CLOCK_CONTROL,
        Start(**head("clock", 0), mode="lockstep", dt=0.2, t_max=1.0, uavs=["uav1"], period=0.0),
        "bad_start",
    )  # type: ignore[arg-type]
    assert (
        inbox.accept(
            CLOCK_CONTROL,
            encode(Start(**head("clock", 0), mode="lockstep", dt=DT, t_max=1.0, uavs=["uav1"], period=0.0)),
        )
        is not None
    )  # type: ignore[arg-type]
    drops(inbox, CLOCK_CONTROL, START, "duplicate")
    drops(inbox, skey("uav2"), state("uav2", 0), "unknown_sender")
    assert inbox.accept(skey("uav1"), encode(state("uav1", 0))) is not None


# -- ticks ------------------------------------------------------------------------------------------
def test_ticks_come_after_the_start_one_by_one_in_the_runs_mode() -> None:
    inbox = Inbox(RUN, ROSTER)
    drops(inbox, keys.tick(RUN), tick(1), "not_started")
    inbox = started(3)
    drops(inbox, keys.tick(RUN), tick(3), "tick_window")  # a copy of the current one
    drops(inbox, keys.tick(RUN), tick(2), "tick_window")  # a past one
    drops(inbox, keys.tick(RUN), tick(10**9), "tick_window")  # far ahead
    drops(inbox, keys.tick(RUN), tick(4, mode="realtime"), "bad_tick")
    drops(inbox, keys.tick(RUN), tick(4, n_states=3), "bad_tick")
    assert inbox.accept(keys.tick(RUN), encode(tick(4))) is not None
    assert inbox.now == 4


def test_states_within_the_window_only() -> None:
    inbox = started(10)
    drops(inbox, skey(), state("uav1", -1), "tick_past")
    drops(inbox, skey(), state("uav1", 10 - PAST_TICKS["lockstep"] - 1), "tick_past")
    drops(inbox, skey(), state("uav1", 10**9), "tick_future")
    drops(inbox, skey(), state("uav1", 10 + FUTURE_TICKS + 1), "tick_future")
    assert inbox.accept(skey(), encode(state("uav1", 10 + FUTURE_TICKS))) is not None


def test_nothing_after_the_runs_last_tick() -> None:
    """A roster that knows the run's last tick (t_max 0.5 s: tick 5) drops states and ticks beyond it."""
    inbox = Inbox(RUN, dataclasses.replace(ROSTER, max_tick=5))
    assert inbox.accept(CLOCK_CONTROL, encode(START)) is not None
    for k in range(1, 4):
        assert inbox.accept(keys.tick(RUN), encode(tick(k))) is not None
    drops(inbox, skey(), state("uav1", 6), "tick_future")  # within the window, beyond the run
    assert inbox.accept(skey(), encode(state("uav1", 5))) is not None
    assert inbox.accept(keys.tick(RUN), encode(tick(4))) is not None
    assert inbox.accept(keys.tick(RUN), encode(tick(5))) is not None
    drops(inbox, keys.tick(RUN), tick(6), "tick_window")


def test_a_resumed_inbox_takes_what_was_accepted_and_skips_the_missed_ticks_once() -> None:
    before = started(3)
    accepted: list[Message] = [START]
    for k in range(4):  # what `started(3)` accepted, in order
        accepted += ([tick(k)] if k else []) + [state("uav1", k), state("uav2", k)]
    inbox = Inbox(RUN, ROSTER)
    inbox.resume(accepted)
    assert inbox.now == before.now == 3 and inbox.n_rejected == 0
    drops(inbox, skey(), state("uav1", 3), "duplicate")  # recorded before the restart
    drops(inbox, skey(), state("uav1", 20), "resync")  # the missed ticks: not a forgery
    assert inbox.accept(keys.tick(RUN), encode(tick(20))) is not None  # the jump, once
    drops(inbox, keys.tick(RUN), tick(30), "tick_window")
    assert inbox.accept(skey(), encode(state("uav1", 20))) is not None
    drops(inbox, skey(), state("uav1", 30), "tick_future")


def test_one_state_per_tick_and_sender_the_first() -> None:
    inbox = started(5)
    drops(inbox, skey(), state("uav1", 5, pos=(2.6, 0.1, 0.0)), "duplicate")
    drops(inbox, skey(), state("uav1", 4), "duplicate")


def test_the_clock_moves_the_window_itself() -> None:
    inbox = Inbox(RUN, ROSTER)
    inbox.start(START)
    inbox.advance(50)
    drops(inbox, skey(), state("uav1", 1), "tick_past")
    assert inbox.accept(skey(), encode(state("uav1", 49))) is not None


# -- physics --------------------------------------------------------------------------------------
@pytest.mark.parametrize("field", ["pos", "vel", "goal"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_every_float_finite(field: str, bad: float) -> None:
    for roster in (None, ROSTER):
        inbox = Inbox(RUN, roster)
        drops(inbox, skey(), state("uav1", 0, **{field: (0.0, bad, 0.0)}), "nonfinite")
    drops(Inbox(RUN), skey(), state("uav1", 0, t=math.nan), "nonfinite")


def test_speed_bounded_and_no_jump_beyond_what_a_uav_can_fly() -> None:
    inbox = started(2)
    drops(inbox, skey(), state("uav1", 3, vel=(7.6, 0.0, 0.0)), "too_fast")
    reach = ROSTER.v_bound * DT * 1 + 1.0
    drops(inbox, skey(), state("uav1", 3, pos=(1.0 + reach + 0.01, 0.0, 0.0)), "jump")
    assert inbox.accept(skey(), encode(state("uav1", 3, pos=(1.0 + reach - 0.01, 0.0, 0.0)))) is not None
    # a first state far from the UAV's start is a jump too (2 m from a peer, say)
    fresh = Inbox(RUN, ROSTER)
    drops(fresh, skey("uav2"), state("uav2", 0, pos=(2.0, 0.0, 0.0)), "jump")


def test_the_jump_reference_is_the_newest_earlier_state_in_any_arrival_order() -> None:
    """Realtime states arrive out of order (jitter) and the window is pruned as ticks pass: a state
    is judged against the sender's newest accepted state of an earlier tick (or its start), as a
    plain reference model of the rule says, over a long shuffled stream with forged jumps."""
    import random

    rng = random.Random(7)
    inbox = Inbox(RUN, ROSTER)
    start = msgspec.structs.replace(START, mode="realtime")
    assert inbox.accept(CLOCK_CONTROL, encode(start)) is not None
    accepted = {0: (0.0, 0.0, 0.0)}  # the reference: tick -> position of every accepted state
    verdicts = set()
    for k in range(1, 400):
        if k % 3 == 0:
            assert inbox.accept(keys.tick(RUN), encode(tick(k, mode="realtime"))) is not None
        for t in sorted({max(0, k - rng.randrange(6)) for _ in range(2)}, key=lambda _: rng.random()):
            if t in accepted:
                continue
            ref = max(x for x in accepted if x < t) if any(x < t for x in accepted) else 0
            reach = ROSTER.v_bound * DT * (t - ref) + 1.0
            x = accepted.get(ref, (0.0, 0.0, 0.0))[0] + rng.choice((0.5, 0.9, 1.02, 3.0)) * reach
            got = inbox.accept(skey(), encode(state("uav1", t, pos=(x, 0.0, 0.0))))
            expect_jump = x - accepted.get(ref, (0.0, 0.0, 0.0))[0] > reach
            assert (got is None) == expect_jump, (k, t, ref, dict(inbox.rejected))
            verdicts.add(expect_jump)
            if got is not None:
                accepted[t] = (x, 0.0, 0.0)
    assert verdicts == {True, False} and inbox.rejected["jump"] > 50
    assert set(inbox.rejected) == {"jump"}  # (every state in the window: the test judges jumps only)


def test_a_uav_keeps_what_it_trusts_after_drops() -> None:
    inbox = started(3)
    for bad in (state("uav1", 4, pos=(math.nan, 0, 0)), state("uav1", 4, vel=(99.0, 0, 0))):
        assert inbox.accept(skey(), encode(bad)) is None
    assert inbox.accept(keys.tick(RUN), encode(tick(4))) is not None
    assert inbox.accept(skey(), encode(state("uav1", 4))) is not None


def test_left_once_within_the_window() -> None:
    inbox = started(5)
    key = keys.control(RUN, "uav", "uav1")
    drops(inbox, key, Left(**head("uav1", 500), swarm="A", reason="arrived"), "tick_window")  # type: ignore[arg-type]
    assert inbox.accept(key, encode(Left(**head("uav1", 5), swarm="A", reason="arrived"))) is not None  # type: ignore[arg-type]
    drops(inbox, key, Left(**head("uav1", 5), swarm="A", reason="arrived"), "duplicate")  # type: ignore[arg-type]


# -- memory ---------------------------------------------------------------------------------------
def test_memory_is_bounded_whatever_arrives() -> None:
    inbox = started(0)
    for n in range(30_000):
        inbox.accept(keys.state(RUN, "A", f"ghost{n}"), encode(state("ghost", 0, sender=f"ghost{n}")))
    assert inbox.rejected["unknown_sender"] == 30_000
    assert len(inbox._routes) <= Inbox.MAX_ROUTES
    assert set(inbox._seen) == {"uav1", "uav2"}
    for k in range(1, 2000):
        assert inbox.accept(keys.tick(RUN), encode(tick(k))) is not None
        assert inbox.accept(skey(), encode(state("uav1", k))) is not None
    # (pruned in batches: at most twice the window)
    assert len(inbox._seen["uav1"]) <= 2 * (PAST_TICKS["lockstep"] + FUTURE_TICKS + 1)


def test_long_forged_keys_are_judged_but_never_cached() -> None:
    """10,000 distinct 4 KB keys would have cached 40 MB of key text."""
    inbox = Inbox(RUN, ROSTER)
    payload = encode(state("uav1", 0))
    for n in range(12_000):
        assert inbox.accept(keys.state(RUN, "A" * 4000, f"uav{n}"), payload) is None
    assert inbox.rejected["sender_mismatch"] == 12_000
    assert sum(map(len, inbox._routes)) <= Inbox.MAX_ROUTES * Inbox.MAX_CACHED_KEY
    assert inbox.accept(skey(), payload) is not None  # the run's own keys still are cached
    assert skey() in inbox._routes
