"""The recording (`states.log`) without a bus: what a crash leaves behind is read back intact.

A kill -9 can cut the last record anywhere (torn length, torn payload) and a disk can corrupt it
(bad CRC): `read_log` keeps every record before it and reports the tail as torn. Sequence gaps are
counted, and a tick completes once no state of it can still come. The realtime section is computed
from a synthetic recording.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.helpers import PAPER
from zenswarm import keys
from zenswarm.analysis.metrics import run_metrics
from zenswarm.analysis.realtime import realtime_section
from zenswarm.analysis.recorder import LOG_FILE, LogWriter, Recording, read_log, trajectory_from_log
from zenswarm.messages import SCHEMA_VERSION, Lagging, Message, Start, Stop, Tick, UavState, UavStats, encode
from zenswarm.scenario import Scenario, load_scenario
from zenswarm.trajectory import Trajectory

RUN = "r1"


def state(sc: Scenario, n: int, tick: int, seq: int) -> UavState:
    u = sc.uavs[n]
    return UavState(
        v=SCHEMA_VERSION,
        run_id=RUN,
        sender=u.id,
        seq=seq,
        tick=tick,
        t=tick * sc.params.dt,
        swarm=u.swarm,
        uav_type=u.uav_type,
        pos=(float(tick), float(n), 0.0),
        vel=u.velocity,
        goal=u.target,
    )


def tick_msg(tick: int, n_states: int) -> Tick:
    return Tick(
        v=SCHEMA_VERSION,
        run_id=RUN,
        sender="clock",
        seq=tick - 1,
        tick=tick,
        t=tick * 0.1,
        mode="lockstep",
        n_states=n_states,
    )


def record(tmp_path: Path, ticks: int) -> tuple[Path, Recording, Scenario]:
    """Ticks 0..ticks-1 of every UAV of paper-4, each followed by the clock's next tick."""
    sc = load_scenario(PAPER[3])
    path = tmp_path / LOG_FILE
    rec = Recording(LogWriter(path), sc, RUN, "lockstep")
    for k in range(ticks):
        for n, u in enumerate(sc.uavs):
            msg = state(sc, n, k, seq=k)
            rec.add(keys.state(RUN, u.swarm, u.id), encode(msg), msg)
        tk = tick_msg(k + 1, len(sc.uavs))
        rec.add(keys.tick(RUN), encode(tk), tk)
    rec.writer.close()
    return path, rec, sc


def test_a_recording_reads_back_whole(tmp_path: Path) -> None:
    path, rec, sc = record(tmp_path, 5)
    assert rec.completed == 4 and rec.gaps == 0
    log = read_log(path)
    assert not log.torn and log.header is not None and log.header.ids == sc.ids
    assert len(log.messages) == 5 * (len(sc.uavs) + 1)
    traj = trajectory_from_log(path)
    assert traj.position.shape == (5, len(sc.uavs), 3)
    assert traj.position[4, 2].tolist() == [4.0, 2.0, 0.0]


def test_a_recording_reads_back_the_facts_of_its_scenario(tmp_path: Path) -> None:
    """The header carries the scenario's facts: the rebuilt run has what `Trajectory.of` derives."""
    path, _rec, sc = record(tmp_path, 3)
    traj = trajectory_from_log(path)
    built = Trajectory.of(
        sc,
        engine="zenoh-lockstep",
        params=sc.params,
        position=traj.position,
        velocity=traj.velocity,
        arrival_time=traj.arrival_time,
    )
    assert (traj.scenario, traj.engine, traj.params) == (built.scenario, built.engine, built.params)
    assert (traj.ids, traj.swarm, traj.uav_type) == (built.ids, built.swarm, built.uav_type)
    assert np.array_equal(traj.target, built.target) and np.array_equal(traj.t, built.t)


@pytest.mark.parametrize("where", ["length", "crc", "payload"])
def test_a_torn_last_record_is_reported_and_the_rest_kept(tmp_path: Path, where: str) -> None:
    path, _, _ = record(tmp_path, 5)
    whole = read_log(path).messages
    data = path.read_bytes()
    payload = len(encode(whole[-1]))  # the last record: u32 length, u32 crc, payload
    cut = {"length": 2, "crc": 6, "payload": 8 + payload // 2}[where]
    path.write_bytes(data[: len(data) - (8 + payload) + cut])
    log = read_log(path)
    assert log.torn
    assert log.messages == whole[:-1]


def test_a_corrupt_last_record_fails_its_crc_and_the_rest_is_kept(tmp_path: Path) -> None:
    path, _, _ = record(tmp_path, 3)
    whole = read_log(path).messages
    data = bytearray(path.read_bytes())
    data[-2] ^= 0xFF  # one flipped byte in the last payload
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert log.torn
    assert log.messages == whole[:-1]


def test_a_sequence_gap_is_counted(tmp_path: Path) -> None:
    sc = load_scenario(PAPER[3])
    rec = Recording(LogWriter(tmp_path / LOG_FILE), sc, RUN, "lockstep")
    u = sc.uavs[0]
    key = keys.state(RUN, u.swarm, u.id)
    for seq in (0, 1, 3):  # seq 2 was lost on the way
        msg = state(sc, 0, seq, seq)
        rec.add(key, encode(msg), msg)
    rec.writer.close()
    assert rec.gaps == 1


def feed(rec: Recording, msg: Message, wall: float | None = None) -> None:
    if wall is not None:
        rec.received(wall)
    match msg:
        case UavState():
            key = keys.state(RUN, msg.swarm, msg.sender)
        case Tick():
            key = keys.tick(RUN)
        case UavStats():
            key = keys.stats(RUN, msg.sender)
        case _:
            key = keys.control(RUN, "clock", "clock")
    rec.add(key, encode(msg), msg)


def uav_stats(sender: str, tick: int, seq: int, *, final: bool, **counts: Any) -> UavStats:
    fields: dict[str, Any] = {"decisions": tick, "stale_decisions": 0, "stale_ages": {}, "coasted": 0}
    fields.update(counts)
    return UavStats(
        v=SCHEMA_VERSION, run_id=RUN, sender=sender, seq=seq, tick=tick, t=tick * 0.1, final=final, **fields
    )


def test_a_tick_completes_only_when_no_state_of_it_can_still_come(tmp_path: Path) -> None:
    """Realtime: uav1 is three ticks late, uav2 coasts through ticks 2-3. The recorder used to close
    a tick once the clock was two ticks on, and the late states then reached the log (metrics.json)
    but not the live metrics; now the live metrics wait for them and equal the final ones."""
    sc = load_scenario(PAPER[3])
    path = tmp_path / LOG_FILE
    rec = Recording(LogWriter(path), sc, RUN, "realtime")
    late: list[UavState] = []
    seq = dict.fromkeys(sc.ids, 0)

    def send(n: int, k: int) -> None:
        msg = state(sc, n, k, seq=seq[sc.ids[n]])
        seq[sc.ids[n]] += 1
        feed(rec, msg)

    for k in range(8):
        for n, u in enumerate(sc.uavs):
            if u.id == "uav1":
                late.append(state(sc, n, k, seq=k))
            elif not (u.id == "uav2" and k in (2, 3)):
                send(n, k)
        if k >= 3:  # uav1's state of tick k-3 comes only now
            feed(rec, late.pop(0))
        feed(rec, tick_msg(k + 1, len(sc.uavs)))
        assert rec.completed == max(k - 3, -1)  # held back by uav1, not by uav2's coasted ticks
    assert rec.behind == 0
    for u in sc.uavs:
        feed(rec, uav_stats(u.id, 7, 0, final=True))
    stop = Stop(v=SCHEMA_VERSION, run_id=RUN, sender="clock", seq=99, tick=8, t=0.8, reason="t_max")
    feed(rec, stop)
    assert rec.all_ended and rec.finished(time.monotonic())
    rec.end()
    rec.flush_metrics()
    rec.writer.close()
    assert rec.completed == 7  # the last tick with a state, as in the rebuilt trajectory
    traj = trajectory_from_log(path)
    assert np.isnan(traj.position[2:4, sc.ids.index("uav2")]).all()  # coasted: no states
    assert np.isnan(traj.position[5:, sc.ids.index("uav1")]).all()  # its last 3 never came
    assert rec.metrics.snapshot() == run_metrics(traj)  # live = final: the same states


def test_the_realtime_section_of_a_synthetic_recording() -> None:
    """Two UAVs at a requested rate of 10 (period 10 ms), ticks 1..1000 arriving every 10 ms of wall
    time except a 2 s stall at tick 500; uav2 coasts through 10 ticks, decides 19 times on stale states."""
    sc = load_scenario(PAPER[0])
    a, b = sc.uavs[0], sc.uavs[1]
    start = Start(
        v=SCHEMA_VERSION, run_id=RUN, sender="clock", seq=0, tick=0, t=0.0, mode="realtime",
        dt=0.1, t_max=100.0, uavs=[a.id, b.id], period=0.01,
    )  # fmt: skip
    msgs: list[Message] = [start]
    walls: list[float] = [0.0]
    wall = 0.0
    for k in range(1, 1001):
        wall += 0.01 + (2.0 if k == 500 else 0.0)
        msgs.append(tick_msg(k, 2))
        walls.append(wall)
        for n in (0, 1):
            msgs.append(state(sc, n, k if n == 0 or k % 50 else k - 2, seq=k))  # every 50th of b: late
            walls.append(wall)
        if k == 60:
            lag = Lagging(
                v=SCHEMA_VERSION, run_id=RUN, sender="clock", seq=1, tick=k, t=6.0, uav_ids=[a.id, b.id]
            )
            msgs.append(lag)
            walls.append(wall)
    msgs.append(uav_stats(a.id, 1000, 0, final=True))
    msgs.append(uav_stats(b.id, 1000, 0, final=True, decisions=990, coasted=10, stale_decisions=19,
                          stale_ages={1: 17, 2: 2, 7: 1}))  # fmt: skip
    walls += [wall, wall]
    traj = Trajectory.of(
        sc, engine="t", params=sc.params, position=np.zeros((1001, len(sc.uavs), 3)),
        velocity=np.ones((1001, len(sc.uavs), 3)), arrival_time={},
    )  # fmt: skip
    rt, series = realtime_section(msgs, walls, traj)
    assert rt["requested_rate"] == pytest.approx(10.0)
    assert rt["achieved_rate"] == pytest.approx(999 * 0.1 / (wall - 0.01))  # from tick 1 to 1000
    assert rt["worst_window_rate"] == pytest.approx(3 * 10 / 5, abs=0.05)  # 3 s of ticks, 2 s stall
    assert (rt["decisions"], rt["stale_decisions"], rt["coasted_ticks"]) == (1990, 19, 10)
    assert rt["stale_decision_share"] == pytest.approx(19 / 1990)
    assert rt["coasted_share"] == pytest.approx(10 / 2000)
    assert rt["stale_state_age_ticks"] == {"median": 1, "p95": 2, "max": 7}
    assert (rt["late_states"], rt["late_state_max_ticks"]) == (20, 2)  # b's every 50th
    assert (rt["missed_ticks"], rt["ticks"]) == (1, 1000)
    assert rt["per_uav"][b.id]["lagging_ticks"] == 1
    assert rt["overloaded"] is True  # the 2 s stall: achieved 8.3 of 10
    assert rt["overload_reasons"] == [f"achieved rate {rt['achieved_rate']:.3g} < 90% of the requested 10"]
    assert series.overloaded and len(series.rate) == len(series.t_rate) - 1
