"""The recording (`states.log`) without a bus: what a crash leaves behind is read back intact.

A kill -9 can cut the last record anywhere (torn length, torn payload) and a disk can corrupt it
(bad CRC): `read_log` keeps every record before it and reports the tail as torn. Sequence gaps are
counted, and a tick completes once the `Tick` that follows it announced its states.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers import PAPER
from zenswarm import keys
from zenswarm.analysis.recorder import LOG_FILE, LogWriter, Recording, read_log, trajectory_from_log
from zenswarm.messages import SCHEMA_VERSION, Tick, UavState, encode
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
