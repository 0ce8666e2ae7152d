"""Wire messages: round trips, and forged or malformed messages dropped and counted."""

from __future__ import annotations

import msgspec
import pytest

from zenswarm import keys
from zenswarm.messages import (
    DECODER,
    SCHEMA_VERSION,
    Inbox,
    Left,
    Metrics,
    Start,
    Tick,
    UavState,
    UavStats,
    encode,
)

RUN = "run-1"


def state(**over: object) -> UavState:
    fields: dict[str, object] = {
        "v": SCHEMA_VERSION,
        "run_id": RUN,
        "sender": "uav3",
        "seq": 7,
        "tick": 12,
        "t": 1.2000000000000002,
        "swarm": "A",
        "uav_type": "fixed_wing",
        "pos": (0.1, -2.0, 1e-300),
        "vel": (5.0, 0.0, -0.0),
        "goal": (1000.0, -8.7, 0.0),
    }
    fields.update(over)
    return UavState(**fields)  # type: ignore[arg-type]


def tick(**over: object) -> Tick:
    fields: dict[str, object] = {
        "v": SCHEMA_VERSION,
        "run_id": RUN,
        "sender": "clock",
        "seq": 0,
        "tick": 1,
        "t": 0.1,
        "mode": "lockstep",
        "n_states": 9,
    }
    fields.update(over)
    return Tick(**fields)  # type: ignore[arg-type]


STATE_KEY = keys.state(RUN, "A", "uav3")


@pytest.mark.parametrize(
    "msg",
    [
        state(),
        tick(),
        Start(
            v=1,
            run_id=RUN,
            sender="clock",
            seq=0,
            tick=0,
            t=0.0,
            mode="realtime",
            dt=0.1,
            t_max=250.0,
            uavs=["uav1", "uav2"],
            period=0.01,
        ),
        Left(v=1, run_id=RUN, sender="uav3", seq=1, tick=40, t=4.0, swarm="A", reason="arrived", stale=2),
        Metrics(
            v=1,
            run_id=RUN,
            sender="recorder",
            seq=3,
            tick=9,
            t=0.9,
            n_live=9,
            min_inter_swarm_m=None,
            min_intra_swarm_m=12.5,
            gaps=0,
            rejected=1,
            values={"violations": 0, "xi_col": None},
        ),
        UavStats(
            v=1,
            run_id=RUN,
            sender="uav3",
            seq=4,
            tick=80,
            t=8.0,
            decisions=71,
            stale_decisions=5,
            stale_ages={1: 6, 3: 1},
            coasted=9,
            final=True,
        ),
    ],
)
def test_message_round_trip_is_exact(msg: object) -> None:
    assert DECODER.decode(encode(msg)) == msg  # type: ignore[arg-type]


def test_state_floats_are_bit_exact_and_array_like() -> None:
    raw = msgspec.msgpack.decode(encode(state()))
    assert raw[0] == "state"
    assert raw[1] == SCHEMA_VERSION  # tag, then the version: array_like
    back = DECODER.decode(encode(state()))
    assert isinstance(back, UavState)
    assert back.pos[2] == 1e-300
    assert str(back.vel[2]) == "-0.0"


def test_inbox_accepts_a_genuine_state() -> None:
    inbox = Inbox(RUN)
    assert inbox.accept(STATE_KEY, encode(state())) == state()
    assert inbox.accept(keys.tick(RUN), encode(tick())) == tick()
    assert inbox.n_rejected == 0


@pytest.mark.parametrize(
    ("key", "payload", "reason"),
    [
        (STATE_KEY, b"\xc1garbage", "malformed"),
        (STATE_KEY, msgspec.msgpack.encode(["state", 1, "x"]), "malformed"),
        (STATE_KEY, msgspec.msgpack.encode({"not": "an array"}), "malformed"),
        (STATE_KEY, encode(state(v=SCHEMA_VERSION + 1)), "schema_version"),
        (STATE_KEY, encode(state(run_id="other-run")), "wrong_run"),
        (keys.state("other-run", "A", "uav3"), encode(state()), "wrong_run_key"),
        (STATE_KEY, encode(tick()), "wrong_type"),
        (keys.tick(RUN), encode(state()), "wrong_type"),
        (STATE_KEY, encode(state(sender="uav4")), "sender_mismatch"),  # uav4 forging on uav3's key
        (keys.state(RUN, "B", "uav3"), encode(state()), "sender_mismatch"),  # wrong swarm in the key
        (keys.tick(RUN), encode(tick(sender="uav1")), "sender_mismatch"),  # a UAV forging a tick
        (f"{keys.run_root(RUN)}/nonsense/x", encode(state()), "unknown_key"),
    ],
)
def test_inbox_drops_and_counts_bad_messages(key: str, payload: bytes, reason: str) -> None:
    inbox = Inbox(RUN)
    assert inbox.accept(key, payload) is None
    assert inbox.rejected == {reason: 1}
    # and it keeps working afterwards
    assert inbox.accept(STATE_KEY, encode(state())) is not None


def stats(**over: object) -> UavStats:
    fields: dict[str, object] = {
        "v": SCHEMA_VERSION,
        "run_id": RUN,
        "sender": "uav3",
        "seq": 0,
        "tick": 20,
        "t": 2.0,
        "decisions": 20,
        "stale_decisions": 1,
        "stale_ages": {2: 1},
        "coasted": 0,
    }
    fields.update(over)
    return UavStats(**fields)  # type: ignore[arg-type]


def test_inbox_validates_uav_stats_like_the_other_messages() -> None:
    inbox = Inbox(RUN)
    key = keys.stats(RUN, "uav3")
    assert key == "zenswarm/v1/r/stats/uav3".replace("/r/", f"/{RUN}/")
    assert inbox.accept(key, encode(stats())) == stats()
    assert stats().final is False  # a periodic one unless said otherwise
    assert inbox.accept(key, encode(stats(sender="uav4"))) is None  # forged on uav3's key
    assert inbox.accept(STATE_KEY, encode(stats())) is None  # stats on a state key
    assert inbox.accept(key, encode(state())) is None  # a state on a stats key
    assert inbox.accept(key, encode(stats(stale_ages={"x": 1}))) is None  # ages are ticks
    assert inbox.accept(key, encode(stats(v=SCHEMA_VERSION + 1))) is None
    assert inbox.rejected == {"sender_mismatch": 1, "wrong_type": 2, "malformed": 1, "schema_version": 1}


def test_keys_are_per_run_with_the_sender_last() -> None:
    assert keys.state("r", "A", "uav1") == "zenswarm/v1/r/state/any/A/uav1"
    assert keys.state("r", "A", "uav1", "-3_12") == "zenswarm/v1/r/state/-3_12/A/uav1"
    assert keys.own_states("r", "A", "uav1") == "zenswarm/v1/r/state/*/A/uav1"
    assert keys.cell_states("r", "0_0") == "zenswarm/v1/r/state/0_0/*/*"
    assert keys.sender_of(keys.state("r", "A", "uav1", "0_0")) == "uav1"
    assert keys.control("r", "uav", "uav1") == "zenswarm/v1/r/control/uav/uav1"
    assert keys.alive("r", "clock", "clock") == "zenswarm/v1/r/alive/clock/clock"
    assert keys.sender_of(keys.tick("r")) == "clock"
    assert keys.sender_of(keys.metrics("r")) == "recorder"
    with pytest.raises(keys.KeyChunkError, match="UAV id"):
        keys.state("r", "A", "uav/1")
    with pytest.raises(keys.KeyChunkError):
        keys.state("r*", "A", "uav1")
