"""The recording (`states.log`) without a bus: what a crash or a bad disk leaves behind is read
back, and what is lost is named.

A kill -9 can cut the last record anywhere (torn marker, length, payload) and a disk can corrupt any
record: `read_log` skips it to the next intact record, keeps every other one and reports the loss
(offset, bytes, records), and `report` prints and stores it. A restarted recorder continues the
log, the gap named; one given another run's log or a foreign file refuses it; a full disk stops
the writer with the file and the cause, and what was written stays readable. Sequence gaps are
counted, and a tick completes once no state of it can still come. The realtime section is computed
from a synthetic recording.
"""

from __future__ import annotations

import contextlib
import json
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from tests.conftest import child_env
from tests.helpers import PAPER
from zenswarm import keys
from zenswarm.analysis.metrics import run_metrics
from zenswarm.analysis.realtime import realtime_section
from zenswarm.analysis.recorder import (
    LOG_FILE,
    MAGIC,
    MAGIC_V1,
    LogWriteError,
    LogWriter,
    Loss,
    Recording,
    header_of,
    print_report,
    read_log,
    recording_section,
    resumable,
    trajectory_from_log,
)
from zenswarm.messages import (
    SCHEMA_VERSION,
    Inbox,
    Lagging,
    Message,
    Roster,
    Start,
    Stop,
    Tick,
    UavState,
    UavStats,
    encode,
)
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


@pytest.mark.parametrize("where", ["sync", "length", "crc", "payload"])
def test_a_torn_last_record_is_reported_and_the_rest_kept(tmp_path: Path, where: str) -> None:
    path, _, _ = record(tmp_path, 5)
    whole = read_log(path).messages
    data = path.read_bytes()
    payload = len(encode(whole[-1]))  # the last record: sync (4), u32 length, u32 crc, payload
    cut = {"sync": 2, "length": 6, "crc": 10, "payload": 12 + payload // 2}[where]
    path.write_bytes(data[: len(data) - (12 + payload) + cut])
    log = read_log(path)
    assert log.torn
    assert log.messages == whole[:-1]
    assert log.losses == [Loss(len(data) - (12 + payload), cut, 1)]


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


def test_a_uav_coming_back_to_a_cell_it_left_is_no_gap(tmp_path: Path) -> None:
    """Spatial interest: a UAV's states come under its cell's key; they are one sequence."""
    sc = load_scenario(PAPER[3])
    rec = Recording(LogWriter(tmp_path / LOG_FILE), sc, RUN, "lockstep")
    u = sc.uavs[0]
    for seq, cell in enumerate(["0_0", "0_1", "0_0", "0_0"]):
        msg = state(sc, 0, seq, seq)
        rec.add(keys.state(RUN, u.swarm, u.id, cell), encode(msg), msg)
    rec.writer.close()
    assert rec.gaps == 0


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


def frames(data: bytes) -> list[tuple[int, int]]:
    """(offset, size) of each record of a format-2 recording, walked by the documented layout."""
    pos, out = len(MAGIC), []
    while pos < len(data):
        size = 12 + struct.unpack_from("<I", data, pos + 4)[0]
        out.append((pos, size))
        pos += size
    return out


@pytest.mark.parametrize("where", ["sync", "length", "crc", "payload"])
def test_a_byte_flipped_mid_log_loses_that_record_only_and_report_names_the_loss(
    tmp_path: Path, where: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """One flipped byte in record 40 of 91 (sync marker, length, CRC or payload): the reader skips
    to the next record; the other 89 messages are kept; report prints and stores the loss."""
    path, _, sc = record(tmp_path, 10)
    whole = read_log(path).messages
    data = bytearray(path.read_bytes())
    offset, size = frames(bytes(data))[41]  # record 41 = message 40 (record 0 is the header)
    data[offset + {"sync": 1, "length": 5, "crc": 9, "payload": 12 + (size - 12) // 2}[where]] ^= 0x20
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert log.messages == whole[:40] + whole[41:]
    assert log.losses == [Loss(offset, size, 1)] and not log.torn
    assert print_report(tmp_path, plots=False, prog="zenswarm") == 0
    err = capsys.readouterr().err
    assert f"{size} unreadable bytes skipped, about 1 records lost ({size} at byte {offset})" in err
    rec = json.loads((tmp_path / "metrics.json").read_text())["recording"]
    assert (rec["corrupt_bytes"], rec["skipped_records"], rec["torn_tail"]) == (size, 1, False)
    assert rec["losses"] == [{"offset": offset, "bytes": size, "records": 1}]
    traj = trajectory_from_log(path)
    lost = whole[40]
    assert isinstance(lost, UavState)
    assert np.isnan(traj.position[lost.tick, sc.ids.index(lost.sender)]).all()
    assert np.isfinite(traj.position).all(axis=2).sum() == 10 * len(sc.uavs) - 1  # all the others


def test_a_garbage_span_mid_log_is_counted_by_its_markers(tmp_path: Path) -> None:
    """Records 20-29 overwritten by zeros but their markers: 10 records lost, the rest kept."""
    path, _, _ = record(tmp_path, 10)
    whole = read_log(path).messages
    data = bytearray(path.read_bytes())
    spans = frames(bytes(data))[20:30]
    for off, size in spans:
        data[off + 4 : off + size] = bytes(size - 4)
    path.write_bytes(bytes(data))
    log = read_log(path)
    start, end = spans[0][0], spans[-1][0] + spans[-1][1]
    assert log.losses == [Loss(start, end - start, 10)]
    assert log.messages == whole[:19] + whole[29:]


def test_a_format_1_recording_still_reads_and_resynchronises_byte_by_byte(tmp_path: Path) -> None:
    path, _, _ = record(tmp_path, 4)
    whole = read_log(path).messages
    data = path.read_bytes()
    old = bytearray(MAGIC_V1)
    for off, size in frames(data):
        old += data[off + 4 : off + size]  # the same records without their sync marker
    old[len(old) // 2] ^= 0xFF
    (tmp_path / "old.log").write_bytes(bytes(old))
    log = read_log(tmp_path / "old.log")
    assert len(log.losses) == 1 and log.losses[0].records == 1
    assert len(log.messages) == len(whole) - 1
    assert [m for m in whole if m in log.messages] == log.messages


def test_states_of_ticks_outside_the_run_are_not_rebuilt(tmp_path: Path) -> None:
    """A recording holding a state of tick max_steps + 1 (and a duplicate of tick 1, another
    position): the rebuilt run ends at the recording's last tick in the run, the first state wins."""
    sc = load_scenario(PAPER[3])
    path = tmp_path / LOG_FILE
    rec = Recording(LogWriter(path), sc, RUN, "lockstep")
    for k in (0, 1):
        feed(rec, state(sc, 0, k, seq=k))
    feed(rec, msgspec.structs.replace(state(sc, 0, 1, seq=2), pos=(9.0, 9.0, 9.0)))
    feed(rec, state(sc, 0, sc.params.max_steps + 1, seq=3))
    rec.writer.close()
    traj = trajectory_from_log(path)
    assert traj.steps == 1
    assert traj.position[1, 0].tolist() == [1.0, 0.0, 0.0]


def test_a_restarted_recording_continues_the_log_and_names_the_gap(tmp_path: Path) -> None:
    """Ticks 0-4 recorded, the recorder killed mid-record (a torn tail), restarted: the ticks 5-9
    it missed are the gap; ticks 10-14 follow in the same file; live metrics = rebuilt ones."""
    sc = load_scenario(PAPER[3])
    path = tmp_path / LOG_FILE
    header = header_of(sc, RUN, "lockstep")
    start = Start(
        v=SCHEMA_VERSION, run_id=RUN, sender="clock", seq=0, tick=0, t=0.0, mode="lockstep",
        dt=sc.params.dt, t_max=sc.params.t_max, uavs=sc.ids, period=0.0,
    )  # fmt: skip

    def through_inbox(rec: Recording, inbox: Inbox, ticks: range) -> None:
        for k in ticks:
            for n, u in enumerate(sc.uavs):
                x, y, z = u.position  # a state the Inbox believes: near the start
                msg = msgspec.structs.replace(state(sc, n, k, seq=k), pos=(x + 0.1 * k, y, z))
                key = keys.state(RUN, u.swarm, u.id)
                if inbox.accept(key, encode(msg)) is not None:
                    rec.add(key, encode(msg), msg)
            tk = tick_msg(k + 1, len(sc.uavs))
            if inbox.accept(keys.tick(RUN), encode(tk)) is not None:
                rec.add(keys.tick(RUN), encode(tk), tk)

    assert resumable(path, header) is None
    first, inbox = Recording(LogWriter(path), sc, RUN, "lockstep"), Inbox(RUN, Roster.of(sc))
    key = keys.control(RUN, "clock", "clock")
    assert inbox.accept(key, encode(start)) is not None
    first.add(key, encode(start), start)
    through_inbox(first, inbox, range(5))
    first.writer.close()
    assert first.completed == 4, inbox.rejected
    with open(path, "ab") as fh:  # killed while writing a record
        fh.write(b"\xc1ZSR\x40\x00")
    before = read_log(path).messages

    resumed = resumable(path, header)
    assert resumed is not None and resumed.messages == before and resumed.torn
    rec, inbox = Recording(LogWriter(path), sc, RUN, "lockstep", resumed), Inbox(RUN, Roster.of(sc))
    inbox.resume(resumed.messages)
    assert rec.completed == 4
    msg = state(sc, 0, 12, seq=12)  # before the first tick heard: beyond the window (now 5, + 4)
    assert inbox.accept(keys.state(RUN, sc.uavs[0].swarm, sc.ids[0]), encode(msg)) is None
    assert inbox.rejected == {"resync": 1}
    tk = tick_msg(10, len(sc.uavs))  # the missed ticks are skipped once
    assert inbox.accept(keys.tick(RUN), encode(tk)) is not None
    rec.add(keys.tick(RUN), encode(tk), tk)
    through_inbox(rec, inbox, range(10, 15))
    assert inbox.rejected == {"resync": 1}  # nothing else dropped
    rec.end()
    rec.flush_metrics()
    rec.writer.close()

    log = read_log(path)
    assert log.header == header and log.restarts == [len(before)]
    assert log.messages[: len(before)] == before and len(log.messages) == len(before) + 1 + 5 * 10
    traj = trajectory_from_log(log)
    assert np.isfinite(traj.position[[0, 1, 2, 3, 4, 10, 11, 12, 13, 14]]).all()
    assert np.isnan(traj.position[5:10]).all()
    section = recording_section(log, traj)
    assert section["gaps"] == [{"ticks": [5, 9], "t_s": [0.5, 0.9]}]
    assert section["restarts"] == [{"after_tick": 4}]
    assert (section["skipped_records"], section["corrupt_bytes"], section["torn_tail"]) == (1, 6, False)
    assert rec.metrics.snapshot() == run_metrics(traj)


@pytest.mark.parametrize("other", ["run_id", "scenario", "foreign", "old_format"])
def test_a_log_of_another_run_or_a_foreign_file_is_refused(tmp_path: Path, other: str) -> None:
    """The recorder service refuses it before connecting (exit 2, one line naming the file), and
    leaves it as it was."""
    out = tmp_path / "run"
    out.mkdir()
    log = out / LOG_FILE
    if other in ("run_id", "scenario"):
        sc = load_scenario(PAPER[0] if other == "scenario" else PAPER[3])
        Recording(LogWriter(log), sc, "r0" if other == "run_id" else RUN, "lockstep").writer.close()
    elif other == "foreign":
        log.write_text("not a recording\n")
    else:
        log.write_bytes(MAGIC_V1)
    before = log.read_bytes()
    cmd = [sys.executable, "-m", "zenswarm.analysis", "record", "--scenario", str(PAPER[3])]
    cmd += ["--run-id", RUN, "--connect", "tcp/127.0.0.1:9", "--out", str(out), "--no-plots"]
    result = subprocess.run(cmd, env=child_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    why = {
        "run_id": f"the recording of run 'r0', not '{RUN}'",
        "scenario": f"run '{RUN}' was recorded with another scenario",
        "foreign": "not a zenswarm recording",
        "old_format": "a recording of the former format",
    }[other]
    assert result.stderr == f"recorder: error: {log}: {why}; refusing to append to it\n"
    assert log.read_bytes() == before


def test_a_write_to_a_full_device_names_the_file_and_the_cause() -> None:
    writer = LogWriter(Path("/dev/full"))
    writer.append(b"x")
    with pytest.raises(LogWriteError) as err:
        writer.flush()
    assert str(err.value) == "/dev/full: write failed: No space left on device (ENOSPC)"
    with pytest.raises(LogWriteError):
        writer.append(b"y")  # nothing more after a failure
    writer.close()  # does not raise again


@contextlib.contextmanager
def small_disk(folder: Path, size: str) -> Iterator[Path]:
    """A tmpfs of `size` mounted on `folder` (skips the test where mounting is not permitted)."""
    folder.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True, text=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {mounted.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_a_full_disk_stops_the_writer_and_what_was_written_stays_readable(tmp_path: Path) -> None:
    sc = load_scenario(PAPER[3])
    with small_disk(tmp_path / "disk", "64k") as disk:
        rec = Recording(LogWriter(disk / LOG_FILE), sc, RUN, "lockstep")
        sent: list[Message] = []

        def fill() -> None:
            for k in range(10_000):
                for n in range(len(sc.uavs)):
                    msg = state(sc, n, k, seq=k)
                    feed(rec, msg)
                    sent.append(msg)
                rec.writer.flush()

        with pytest.raises(LogWriteError) as err:
            fill()
        rec.writer.close()
        assert str(err.value) == f"{disk / LOG_FILE}: write failed: No space left on device (ENOSPC)"
        log = read_log(disk / LOG_FILE)
    assert len(log.messages) > 100 and log.messages == sent[: len(log.messages)]
    assert len(log.losses) <= 1  # at most a torn last record


@pytest.mark.parametrize("mixed", ["another run", "a UAV the header does not list", "another swarm"])
def test_report_refuses_a_recording_whose_messages_are_not_its_headers(
    tmp_path: Path, mixed: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _rec, sc = record(tmp_path, 3)
    stray = state(sc, 0, 3, seq=3)
    if mixed == "another run":
        stray = msgspec.structs.replace(stray, run_id="r2")
    elif mixed == "a UAV the header does not list":
        stray = msgspec.structs.replace(stray, sender="uav99")
    else:
        stray = msgspec.structs.replace(stray, swarm=sc.uavs[-1].swarm)
    writer = LogWriter(path)
    writer.append(encode(stray))
    writer.close()
    assert print_report(tmp_path, plots=False, prog="zenswarm") == 2
    err = capsys.readouterr().err
    assert err.startswith(f"zenswarm: error: {path}: ") and err.count("\n") == 1, err
    assert err.endswith("; refusing to rebuild the run from it\n")
    assert not (tmp_path / "metrics.json").exists()
