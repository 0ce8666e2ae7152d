"""The recorder: every message of a run appended to `states.log`, running metrics on the bus, and
at the end the same outputs as `zenswarm simulate` (metrics.json, trajectory.npz, figures).

Recording format (`states.log`, append-only, crash-consistent)::

    b"ZSWLOG2\\n"                                        magic, once
    repeat: SYNC | u32 length (LE) | u32 crc32 (LE) | payload   one record per message

`SYNC` is the 4 bytes `c1 5a 53 52` (0xc1 is the one byte msgpack never uses as a type). The first
record's payload is a `LogHeader` (run id, scenario facts and params); the others are the wire
messages exactly as received (msgpack, after validation), each batch of them preceded by a
`Received` record (the recorder's monotonic wall time when it took the batch: the arrival times
behind the realtime figures). A recorder restarted with the same run id and scenario appends to
the same file, first a `Restarted` record; one given a log of another run or a foreign file
refuses it (`LogRefused`). The recorder takes what arrived every `BATCH_PERIOD_S` (at once for a
control message) and flushes each batch to the OS, so a crash (even kill -9) loses at most the
messages of the last 20 ms. A write that fails (a full disk: ENOSPC) stops the recorder with an
error naming the file and the cause; what was written before stays readable.

Reading never stops at a bad record: a record whose sync marker, length (> `MAX_RECORD` or past the
end), CRC or payload is wrong is skipped by scanning forward for the next `SYNC` that starts a whole
record with a matching CRC and a payload that decodes; the skipped bytes, and the records in them
(1 + the markers among them), are reported (`Loss`). A torn last record (kill -9) is one such loss
at the end. The former format `ZSWLOG1` (no marker) is still read, resynchronising byte by byte.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import itertools
import math
import os
import struct
import sys
import time
import zlib
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Final, NamedTuple

import msgspec
import numpy as np

from zenswarm import keys
from zenswarm.access import Auth
from zenswarm.analysis.running_metrics import RunningMetrics
from zenswarm.bus import Bus, Sample
from zenswarm.keys import RECORDER_ID
from zenswarm.lifecycle import ServiceError, run_service
from zenswarm.messages import (
    SCHEMA_VERSION,
    Inbox,
    Left,
    Lost,
    Message,
    Metrics,
    Mode,
    Roster,
    Stop,
    UavState,
    UavStats,
    encode,
)
from zenswarm.model import natural_key
from zenswarm.params import Params
from zenswarm.scenario import Scenario
from zenswarm.trajectory import Trajectory

if TYPE_CHECKING:
    from zenswarm.analysis.outputs import FigureOptions

MAGIC: Final = b"ZSWLOG2\n"
MAGIC_V1: Final = b"ZSWLOG1\n"
"""The former format: records without `SYNC` (read, never written)."""
SYNC: Final = b"\xc1ZSR"
MAX_RECORD: Final = 1 << 24
"""Bytes; a longer length field is corrupt (a header of 10 000 UAVs is about 1 MB)."""
LOG_FILE: Final = "states.log"
_FRAME: Final = struct.Struct("<II")
METRICS_PERIOD_S = 0.25
"""Minimum wall time between two published `Metrics` (the snapshot costs O(N²))."""
BATCH_PERIOD_S = 0.02
"""Wall time between two takes of what arrived (a control message is taken at once). Waking once
per batch, not once per tick, is what keeps the recorder cheap at high tick rates."""
MAX_PENDING_TICKS = 256
"""Complete ticks the recorder batches for the running metrics (it also feeds them at every publication)."""
END_GRACE_S = 2.0
"""After the clock's Stop: how long the recorder waits for the UAVs' last states and final stats
(at least; `Recording.end_grace_s`)."""
END_GRACE_PER_UAV_S = 0.01


class LogHeader(msgspec.Struct, frozen=True, array_like=True, tag="log_header"):
    v: int
    run_id: str
    scenario: str
    mode: str
    params_json: str
    ids: list[str]
    swarm: list[str]
    uav_type: list[str]
    target: list[tuple[float, float, float]]
    comm_json: str = ""  # the run's link conditions (`zenswarm.comm.CommParams`, JSON); "" before them
    seed: int = 0  # the seed of the communication model


class Received(msgspec.Struct, frozen=True, array_like=True, tag="received"):
    """The recorder took the messages that follow (up to the next `Received`) at `wall` [s,
    monotonic clock of the recorder's host]."""

    wall: float


class Rejected(msgspec.Struct, frozen=True, array_like=True, tag="rejected"):
    """What the recorder's `Inbox` dropped, by reason (`messages.Inbox`): its last record."""

    counts: dict[str, int]


class Restarted(msgspec.Struct, frozen=True, array_like=True, tag="restarted"):
    """A recorder restarted with the same run appends from here; `wall` [s, monotonic clock of the
    recorder's host] when. What the bus carried meanwhile is not in the recording."""

    wall: float


_LOG_DECODER: Final = msgspec.msgpack.Decoder(LogHeader | Received | Rejected | Restarted | Message)
_Record = LogHeader | Received | Rejected | Restarted | Message


class LogRefused(ServiceError):
    """`states.log` exists and is not this run's recording (another run id or scenario, a foreign
    file): the recorder does not append to it."""


class LogWriteError(ServiceError):
    """A write to `states.log` failed (a full disk, an I/O error): the message names file and cause."""


def header_of(scenario: Scenario, run_id: str, mode: str) -> LogHeader:
    return LogHeader(
        v=SCHEMA_VERSION,
        run_id=run_id,
        scenario=scenario.name,
        mode=mode,
        params_json=msgspec.json.encode(scenario.params).decode(),
        ids=scenario.ids,
        swarm=[u.swarm for u in scenario.uavs],
        uav_type=[u.uav_type for u in scenario.uavs],
        target=[u.target for u in scenario.uavs],
        comm_json=msgspec.json.encode(scenario.comm).decode(),
        seed=scenario.comm_seed,
    )


def run_info(header: LogHeader | None) -> dict[str, Any]:
    """What metrics.json says about the run's link conditions: {"comm": {...}, "seed": S}
    (empty for a recording made before they existed)."""
    if header is None or not header.comm_json:
        return {}
    return {"comm": msgspec.json.decode(header.comm_json), "seed": header.seed}


def _write_failed(path: Path, exc: OSError) -> LogWriteError:
    code = errno.errorcode.get(exc.errno or 0)
    return LogWriteError(f"{path}: write failed: {exc.strerror or exc}" + (f" ({code})" if code else ""))


class LogWriter:
    """Appends framed records; `flush()` hands them to the OS (survives a process crash). A failed
    write raises `LogWriteError`; after one, nothing more is written."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fresh = not path.exists() or path.stat().st_size == 0
        self.records = 0
        self.failed = False
        try:
            self._fh: BinaryIO = open(path, "ab")  # noqa: SIM115 (closed in close())
            if self.fresh:
                self._fh.write(MAGIC)
        except OSError as exc:
            raise _write_failed(path, exc) from None

    def append(self, payload: bytes) -> None:
        self._guard(lambda: self._fh.write(SYNC + _FRAME.pack(len(payload), zlib.crc32(payload)) + payload))
        self.records += 1

    def flush(self) -> None:
        self._guard(self._fh.flush)

    def _guard(self, write: Callable[[], object]) -> None:
        if self.failed:
            raise LogWriteError(f"{self.path}: not writable since a failed write")
        try:
            write()
        except OSError as exc:
            self.failed = True
            raise _write_failed(self.path, exc) from None

    def close(self) -> None:
        if self._fh.closed:
            return
        if self.failed:  # what is buffered would fail again: drop it (the file holds what it holds)
            with contextlib.suppress(OSError):
                self._fh.close()
            return
        try:
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as exc:
            self.failed = True
            raise _write_failed(self.path, exc) from None
        finally:
            with contextlib.suppress(OSError):
                self._fh.close()


class Loss(NamedTuple):
    """Bytes of a recording that held no readable record: from `offset` [bytes into the file],
    `size` bytes, about `records` records (1 + the sync markers among them)."""

    offset: int
    size: int
    records: int


@dataclass
class LogContents:
    header: LogHeader | None
    messages: list[Message]
    received: list[float] = field(default_factory=list)  # per message: its batch's wall time, or NaN
    rejected: dict[str, int] | None = None  # what the recorder dropped, by reason (None: not said)
    losses: list[Loss] = field(default_factory=list)  # unreadable spans, in file order
    restarts: list[int] = field(default_factory=list)  # per `Restarted`: how many messages came before it
    size: int = 0  # bytes of the file

    @property
    def torn(self) -> bool:
        """The file ends in an unreadable span (a torn last record: a crash during a write)."""
        return bool(self.losses) and self.losses[-1].offset + self.losses[-1].size == self.size


def _record_at(data: bytes, pos: int, sync: bytes) -> tuple[_Record, int] | None:
    """The record framed at `pos` and the offset after it, or None if it is not a whole, intact one."""
    if sync and not data.startswith(sync, pos):
        return None
    start = pos + len(sync)
    if start + _FRAME.size > len(data):
        return None
    length, crc = _FRAME.unpack_from(data, start)
    end = start + _FRAME.size + length
    if length > MAX_RECORD or end > len(data):
        return None
    payload = data[start + _FRAME.size : end]
    if zlib.crc32(payload) != crc:
        return None
    try:
        return _LOG_DECODER.decode(payload), end
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


def _resync(data: bytes, pos: int, sync: bytes) -> Loss:
    """The unreadable span from `pos` (where a record should start) to the next intact record."""
    nxt = pos + 1
    while nxt < len(data):
        if sync:
            nxt = data.find(sync, nxt)
            if nxt < 0:
                nxt = len(data)
                break
        if _record_at(data, nxt, sync) is not None:
            break
        nxt += 1
    records = 1 + (data.count(sync, pos + 1, nxt) if sync else 0)
    return Loss(pos, nxt - pos, records)


def iter_records(path: Path, data: bytes | None = None) -> Iterator[tuple[int, _Record | Loss]]:
    """(offset, record) of every record of a `states.log` in file order, a `Loss` for each
    unreadable span (see `read_log`). ValueError if the file is not a recording."""
    data = Path(path).read_bytes() if data is None else data
    if data.startswith(MAGIC):
        sync, pos = SYNC, len(MAGIC)
    elif data.startswith(MAGIC_V1):
        sync, pos = b"", len(MAGIC_V1)
    else:
        raise ValueError(f"{path}: not a zenswarm recording (bad magic)")
    while pos < len(data):
        got = _record_at(data, pos, sync)
        if got is None:
            loss = _resync(data, pos, sync)
            yield pos, loss
            pos += loss.size
            continue
        yield pos, got[0]
        pos = got[1]


def read_log(path: Path) -> LogContents:
    """Every intact record of a `states.log`; unreadable spans are skipped and listed
    (`LogContents.losses`), never raised. ValueError if the file is not a recording."""
    data = Path(path).read_bytes()
    log = LogContents(None, [], size=len(data))
    wall = math.nan
    for _offset, rec in iter_records(path, data):
        if isinstance(rec, Loss):
            log.losses.append(rec)
        elif isinstance(rec, LogHeader):
            if log.header is None:
                log.header = rec
        elif isinstance(rec, Received):
            wall = rec.wall
        elif isinstance(rec, Rejected):
            log.rejected = dict(rec.counts)
        elif isinstance(rec, Restarted):
            log.restarts.append(len(log.messages))
            wall = math.nan
        else:
            log.messages.append(rec)
            log.received.append(wall)
    return log


def header_mismatch(log: LogContents) -> str | None:
    """Why the messages of `log` are not those of the run its header describes, or None. The
    recorder takes only its own run's messages, and states only from the header's UAVs with their
    swarms, so any other is a recording that was mixed up (another run appended, a file spliced)."""
    h = log.header
    if h is None:
        return None
    runs = collections.Counter(m.run_id for m in log.messages if m.run_id != h.run_id)
    if runs:
        (other, n), *_ = runs.most_common(1)
        total = sum(runs.values())
        return f"its header is of run {h.run_id!r}, but {total} messages are of another ({other!r}: {n})"
    swarm_of = dict(zip(h.ids, h.swarm, strict=True))
    strangers = sorted(
        {m.sender for m in log.messages if isinstance(m, UavState) and swarm_of.get(m.sender) != m.swarm}
    )
    if strangers:
        shown = ", ".join(strangers[:5]) + (", …" if len(strangers) > 5 else "")
        return f"states of UAVs its header does not list, or in another swarm ({shown})"
    return None


def trajectory_from_log(path: Path | LogContents) -> Trajectory:
    """Rebuild the run's `Trajectory` from a recording (rows NaN where a UAV had no state). A state
    counts if its sender and swarm are the header's and its tick within the run (0..max_steps);
    the first state of a (tick, UAV) wins, as in the recorder's `Inbox`."""
    log = read_log(path) if isinstance(path, Path) else path
    h = log.header
    if h is None:
        raise ValueError(f"{path}: no header record")
    problem = header_mismatch(log)
    if problem is not None:
        where = path if isinstance(path, Path) else "the recording"
        raise ValueError(f"{where}: {problem}; refusing to rebuild the run from it")
    params = msgspec.json.decode(h.params_json.encode(), type=Params)
    row = {u: n for n, u in enumerate(h.ids)}
    swarm_of = dict(zip(h.ids, h.swarm, strict=True))
    last = params.max_steps
    states = [
        m
        for m in log.messages
        if isinstance(m, UavState) and swarm_of.get(m.sender) == m.swarm and 0 <= m.tick <= last
    ]
    steps = max((s.tick for s in states), default=0)
    n = len(h.ids)
    position = np.full((steps + 1, n, 3), np.nan)
    velocity = np.full((steps + 1, n, 3), np.nan)
    seen: set[tuple[int, str]] = set()
    for s in states:
        if (s.tick, s.sender) in seen:
            continue
        seen.add((s.tick, s.sender))
        position[s.tick, row[s.sender]] = s.pos
        velocity[s.tick, row[s.sender]] = s.vel
    arrival: dict[str, float | None] = dict.fromkeys(sorted(set(h.swarm)))
    for m in log.messages:
        if isinstance(m, Left) and m.reason == "arrived" and arrival.get(m.swarm) is None:
            arrival[m.swarm] = (m.tick - 1) * params.dt  # the engine's `step_count * dt`
    return Trajectory(
        scenario=h.scenario,
        engine=f"zenoh-{h.mode}",
        params=params,
        t=np.arange(steps + 1, dtype=np.float64) * params.dt,
        ids=list(h.ids),
        swarm=list(h.swarm),
        uav_type=list(h.uav_type),
        target=np.array(h.target, dtype=np.float64).reshape(-1, 3),
        position=position,
        velocity=velocity,
        arrival_time=arrival,
    )


def recording_section(log: LogContents, traj: Trajectory) -> dict[str, Any]:
    """What metrics.json says about the recording itself (`recording`): `corrupt_bytes` and
    `skipped_records` (unreadable spans, each in `losses` as {offset, bytes, records}), `torn_tail`,
    `restarts` (each {after_tick}: the newest state recorded before it) and `gaps` (each {ticks:
    [first, last], t_s: [first, last]}: ticks between the first and last state with no state at all)."""
    dt = traj.params.dt
    newest, restarts, i = -1, [], 0
    for n in log.restarts:
        for m in log.messages[i:n]:
            if isinstance(m, UavState):
                newest = max(newest, m.tick)
        restarts.append({"after_tick": newest})
        i = n
    present = [int(k) for k in np.flatnonzero(np.isfinite(traj.position[:, :, 0]).any(axis=1))]
    gaps = [
        {"ticks": [a + 1, b - 1], "t_s": [round((a + 1) * dt, 6), round((b - 1) * dt, 6)]}
        for a, b in itertools.pairwise(present)
        if b > a + 1
    ]
    return {
        "corrupt_bytes": sum(loss.size for loss in log.losses),
        "skipped_records": sum(loss.records for loss in log.losses),
        "losses": [
            {"offset": loss.offset, "bytes": loss.size, "records": loss.records} for loss in log.losses
        ],
        "torn_tail": log.torn,
        "restarts": restarts,
        "gaps": gaps,
    }


def recording_warning(metrics: dict[str, object]) -> str | None:
    """The warning line of a recording with unreadable spans, restarts or gaps (None if whole)."""
    rec = metrics.get("recording")
    if not isinstance(rec, dict):
        return None
    parts = []
    if rec["losses"]:
        where = ", ".join(f"{x['bytes']} at byte {x['offset']}" for x in rec["losses"][:3])
        more = f", … ({len(rec['losses'])} spans)" if len(rec["losses"]) > 3 else ""
        parts.append(
            f"{rec['corrupt_bytes']} unreadable bytes skipped, about {rec['skipped_records']} records lost"
            f" ({where}{more})"
        )
    if rec["restarts"]:
        after = ", ".join(str(r["after_tick"]) for r in rec["restarts"])
        parts.append(f"{len(rec['restarts'])} recorder restart(s) (after tick {after})")
    if rec["gaps"]:
        spans = ", ".join(f"{g['ticks'][0]}-{g['ticks'][1]}" for g in rec["gaps"][:5])
        spans += f", … ({len(rec['gaps'])} gaps)" if len(rec["gaps"]) > 5 else ""
        parts.append(f"no states in ticks {spans}")
    if not parts:
        return None
    return "warning: recording " + "; ".join(parts) + " (metrics.json 'recording')"


def finalize(out_dir: Path, *, plots: bool = True, figures: FigureOptions | None = None) -> dict[str, Any]:
    """Write metrics.json, trajectory.npz (and figures) from `out_dir/states.log`; metrics get a
    `recording` section (`recording_section`), a realtime run's a `realtime` section and its
    figures `realtime.png` (`analysis.realtime`)."""
    from zenswarm.analysis.outputs import write_outputs
    from zenswarm.analysis.realtime import realtime_section

    log = read_log(Path(out_dir) / LOG_FILE)
    problem = header_mismatch(log)
    if problem is not None:
        raise ValueError(f"{Path(out_dir) / LOG_FILE}: {problem}; refusing to rebuild the run from it")
    traj = trajectory_from_log(log)
    realtime = None
    if log.header is not None and log.header.mode == "realtime":
        realtime = realtime_section(log.messages, log.received, traj)
    info = run_info(log.header)
    if log.rejected is not None:
        info["rejected"] = dict(sorted(log.rejected.items()))
    info["recording"] = recording_section(log, traj)
    return write_outputs(traj, Path(out_dir), plots=plots, run_info=info, realtime=realtime, figures=figures)


def report_dir(out_dir: Path, *, plots: bool = True, figures: FigureOptions | None = None) -> dict[str, Any]:
    """Rebuild `out_dir`'s metrics.json, trajectory.npz and figures from its recording.

    A folder written by `zenswarm launch` holds `states.log` (every message as recorded); the
    outputs are rebuilt from it, so this also completes the outputs of a run that crashed. A folder
    with only a trajectory.npz (from `zenswarm simulate`) is re-rendered from that. Returns the
    metrics (with what the recording lost in `recording`); raises FileNotFoundError or ValueError
    for a folder that is not a run folder.
    """
    log = Path(out_dir) / LOG_FILE
    if log.is_file():
        return finalize(out_dir, plots=plots, figures=figures)
    from zenswarm.analysis.outputs import render_report

    return render_report(out_dir, plots=plots, figures=figures)


def resumable(path: Path, header: LogHeader) -> LogContents | None:
    """What `path` already holds if a recorder of the run of `header` continues it (same run id
    and scenario: a restart), None if there is nothing to continue. Raises `LogRefused` naming the
    file for a foreign file or another run's recording."""
    if path.exists() and (not path.is_file() or path.stat().st_size > 0):
        try:
            log = read_log(path)
        except ValueError:
            raise LogRefused(f"{path}: not a zenswarm recording; refusing to append to it") from None
        except OSError as exc:
            why = f"cannot read it ({exc.strerror or exc})"
            raise LogRefused(f"{path}: {why}; refusing to append to it") from None
        with open(path, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                raise LogRefused(f"{path}: a recording of the former format; refusing to append to it")
        h = log.header
        if h is None:
            raise LogRefused(f"{path}: a recording without a readable header; refusing to append to it")
        if h.run_id != header.run_id:
            raise LogRefused(
                f"{path}: the recording of run {h.run_id!r}, not {header.run_id!r}; refusing to append to it"
            )
        other = [f for f in header.__struct_fields__ if getattr(h, f) != getattr(header, f)]
        if other:
            raise LogRefused(
                f"{path}: run {h.run_id!r} was recorded with another {other[0]}; refusing to append to it"
            )
        return log
    return None


@dataclass
class Recording:
    """The recorder's bookkeeping, bus-free: log every message, detect sequence gaps, feed
    `RunningMetrics` once a tick is complete.

    Tick k is complete when no state of it can still come: every UAV has sent a state of tick k or
    later, or has ended (`Left`, `Lost`, or its final `UavStats`). A UAV publishes its states in
    tick order on one link, so a newer state means it will never send one of k (realtime: it
    coasted through k). The running metrics thus see exactly the states the log holds, and the
    live figures agree with metrics.json, which is rebuilt from the log; `end()` completes the
    rest when the run is over.

    Given `resumed` (what the log of this run already holds, `open_log`), it takes those messages
    as recorded, so the live metrics cover the whole run, and appends a `Restarted` record instead
    of the header."""

    writer: LogWriter
    scenario: Scenario
    run_id: str
    mode: Mode
    resumed: LogContents | None = None
    metrics: RunningMetrics = field(init=False)
    gaps: int = 0
    completed: int = -1  # last complete tick (fed to `metrics` by `flush_metrics`)
    stop: Stop | None = None
    _seq: dict[str, int] = field(default_factory=dict)
    _by_tick: dict[int, list[UavState]] = field(default_factory=lambda: defaultdict(list))
    _newest: dict[str, int] = field(default_factory=dict)  # UAV -> tick of its newest state
    _ended: set[str] = field(default_factory=set)  # UAVs that left, were lost or sent final stats
    _ids: frozenset[str] = field(init=False)  # the scenario's UAVs
    _open: collections.Counter[int] = field(init=False)  # newest tick -> UAVs not ended (-1: none yet)
    stop_at: float | None = None  # wall time [s] the clock's Stop was taken
    behind: int = 0  # states that came after their tick was fed to the metrics (0 if links are FIFO)
    n_live: int = 0  # UAV states in the last completed tick
    _ranks: dict[str, tuple[tuple[int, int | str], ...]] = field(default_factory=dict)
    _pending: list[tuple[int, list[UavState]]] = field(default_factory=list)  # complete, not yet fed

    def __post_init__(self) -> None:
        sc = self.scenario
        self._ids = frozenset(sc.ids)
        self._open = collections.Counter({-1: len(self._ids)})
        self.metrics = RunningMetrics(
            sc.params,
            scenario=sc.name,
            engine=f"zenoh-{self.mode}",
            targets={u.id: u.target for u in sc.uavs},
            labels=sc.labels,
        )
        if self.resumed is None:
            self.writer.append(encode_header(header_of(sc, self.run_id, self.mode)))
            return
        for msg in self.resumed.messages:
            self._track(msg)
        self._complete()
        self.writer.append(msgspec.msgpack.encode(Restarted(time.monotonic())))

    def _rank(self, state: UavState) -> tuple[tuple[int, int | str], ...]:
        key = self._ranks.get(state.sender)
        if key is None:
            key = self._ranks[state.sender] = natural_key(state.sender)
        return key

    def add(self, key: str, payload: bytes, msg: Message) -> list[int]:
        """Record one validated message; returns the ticks that became complete."""
        self.writer.append(payload)
        # a UAV's states are one sequence whatever cell key they came under (spatial interest)
        stream = f"states of {msg.sender}" if isinstance(msg, UavState) else key
        expected = self._seq.get(stream)
        if expected is not None and msg.seq != expected:
            self.gaps += 1
            print(f"recorder: sequence gap on {stream}: expected {expected}, got {msg.seq}", file=sys.stderr)
        self._seq[stream] = msg.seq + 1
        self._track(msg)
        return self._complete()

    def _track(self, msg: Message) -> None:
        match msg:
            case UavState():
                if msg.tick <= self.completed:
                    self.behind += 1  # kept in the log; warned about at the end
                else:
                    self._by_tick[msg.tick].append(msg)
                old = self._newest.get(msg.sender, -1)
                if msg.tick > old:
                    self._newest[msg.sender] = msg.tick
                    if msg.sender not in self._ended and msg.sender in self._ids:
                        self._move(old, msg.tick)
            case Left():
                if msg.reason == "arrived":
                    self.metrics.record_arrival(msg.swarm, (msg.tick - 1) * self.scenario.params.dt)
                self._end(msg.sender)
            case Lost():
                self._end(msg.uav_id)
            case UavStats() if msg.final:
                self._end(msg.sender)
            case Stop():
                self.stop = msg
                self.stop_at = time.monotonic()
            case _:
                pass

    def received(self, wall: float) -> None:
        """The messages added next were taken at `wall` [s, monotonic] (a `Received` record)."""
        self.writer.append(msgspec.msgpack.encode(Received(wall)))

    @property
    def all_ended(self) -> bool:
        """Every UAV of the scenario left, was lost or sent its final stats: nothing more comes."""
        return self._ended >= self._ids

    def finished(self, now: float) -> bool:
        """The clock stopped and every UAV ended, or `end_grace_s` passed since the Stop."""
        return self.stop_at is not None and (self.all_ended or now - self.stop_at >= self.end_grace_s)

    @property
    def end_grace_s(self) -> float:
        """How long after the Stop the UAVs' last messages are waited for [s]: `END_GRACE_S`, and
        `END_GRACE_PER_UAV_S` per UAV (a process of 100 agents ends them one after the other)."""
        return max(END_GRACE_S, END_GRACE_PER_UAV_S * len(self._ids))

    def end(self) -> list[int]:
        """The run is over: complete every tick still open (what did not come never will), up to
        the last one with a state, as `trajectory_from_log` does."""
        return self._complete(upto=max(self._by_tick, default=self.completed))

    def _move(self, old: int, new: int) -> None:
        """A UAV not ended has a newer newest tick (`_open` counts them by newest tick)."""
        self._open[new] += 1
        self._drop(old)

    def _drop(self, tick: int) -> None:
        n = self._open[tick] - 1
        if n:
            self._open[tick] = n
        else:
            del self._open[tick]

    def _end(self, uav_id: str) -> None:
        if uav_id not in self._ended:
            self._ended.add(uav_id)
            if uav_id in self._ids:
                self._drop(self._newest.get(uav_id, -1))

    def _watermark(self) -> int:
        """The newest tick no state can still come for: the oldest newest tick of the UAVs not
        ended (O(distinct ticks in flight) per message, not O(N))."""
        if self._open:
            return min(self._open)
        return max(self._by_tick, default=self.completed)

    def _complete(self, upto: int | None = None) -> list[int]:
        done = []
        last = self._watermark() if upto is None else max(upto, self._watermark())
        while self.completed < last:
            k = self.completed + 1
            states = self._by_tick.pop(k, [])
            states.sort(key=self._rank)  # arrival order varies; a stable order keeps the metrics' cache warm
            self._pending.append((k, states))
            self.completed = k
            self.n_live = len(states)
            done.append(k)
        if len(self._pending) >= MAX_PENDING_TICKS:
            self.flush_metrics()
        return done

    def flush_metrics(self) -> None:
        """Feed the completed ticks not yet in `metrics` (runs of the same UAVs in one batch)."""
        pending, self._pending = self._pending, []
        dt = self.scenario.params.dt
        n = 0
        while n < len(pending):
            members = [(s.sender, s.swarm) for s in pending[n][1]]
            end = n + 1
            while end < len(pending) and [(s.sender, s.swarm) for s in pending[end][1]] == members:
                end += 1
            run = [states for _, states in pending[n:end]]
            self.metrics.update_many(
                np.array([k * dt for k, _ in pending[n:end]]),
                [u for u, _ in members],
                [label for _, label in members],
                np.array([[s.pos for s in states] for states in run]).reshape(end - n, len(members), 3),
                np.array([[s.vel for s in states] for states in run]).reshape(end - n, len(members), 3),
            )
            n = end


def encode_header(h: LogHeader) -> bytes:
    return msgspec.msgpack.encode(h)


@dataclass
class RecorderConfig:
    scenario: Scenario
    run_id: str
    connect: str
    out_dir: Path
    mode: Mode = "lockstep"
    plots: bool = True
    auth: Auth | None = None  # this service's credentials (`zenswarm.access`)


async def record_run(cfg: RecorderConfig) -> int:
    """Record until the clock's `Stop`, then write the outputs; exit code 0. An existing log of
    this run is continued (`resumable`); a failed write ends the recording (`LogWriteError`, also
    said on the bus as `Metrics.stopped`). Refuses a run that already has a live recorder
    (`RunIdTaken`, exit 2) before it touches `out_dir`."""
    async with Bus(cfg.connect, auth=cfg.auth) as bus:
        await bus.refuse_live_run(cfg.run_id, ("recorder", RECORDER_ID))
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    path = cfg.out_dir / LOG_FILE
    resumed = resumable(path, header_of(cfg.scenario, cfg.run_id, cfg.mode))
    writer = LogWriter(path)
    inbox = Inbox(cfg.run_id, Roster.of(cfg.scenario))
    try:
        rec = Recording(writer, cfg.scenario, cfg.run_id, cfg.mode, resumed)
    except BaseException:
        writer.close()
        raise
    if resumed is not None:
        inbox.resume(resumed.messages)
        print(f"recorder: continuing {path} ({len(resumed.messages)} messages recorded)", file=sys.stderr)
    metrics_key = keys.metrics(cfg.run_id, RECORDER_ID)
    seq = 0
    last_pub = -1e9
    try:
        async with Bus(cfg.connect, auth=cfg.auth) as bus:
            # lazy: everything queues until a control message wakes us, or `BATCH_PERIOD_S` passed
            ours = keys.all_metrics(cfg.run_id).removesuffix("*")
            sub = bus.subscribe(
                f"{keys.run_root(cfg.run_id)}/**",
                remote_only=True,
                wake_on=(keys.control_prefix(cfg.run_id),),
            )
            bus.declare_token(keys.alive(cfg.run_id, "recorder", RECORDER_ID))
            while True:
                try:
                    batch = await sub.batch(BATCH_PERIOD_S)
                except TimeoutError:
                    batch = sub.pending()
                try:
                    finished = _take(rec, inbox, batch, ours)
                except LogWriteError as exc:  # say it on the bus too: its log may be on the full disk
                    stopped = msgspec.structs.replace(metrics_message(rec, inbox, seq), stopped=str(exc))
                    bus.publish(metrics_key, encode(stopped))
                    raise
                now = time.monotonic()
                if rec.completed >= 0 and (now - last_pub >= METRICS_PERIOD_S or finished):
                    bus.publish(metrics_key, encode(metrics_message(rec, inbox, seq)))
                    seq, last_pub = seq + 1, now
                if finished:
                    break
    finally:
        writer.close()
    assert rec.stop is not None
    try:
        summary = finalize(cfg.out_dir, plots=cfg.plots)
    except OSError as exc:
        raise ServiceError(f"{cfg.out_dir}: cannot write the outputs: {exc.strerror or exc}") from None
    d = summary.get("min_inter_swarm_distance_m")
    behind = f", {rec.behind} states after their tick was complete" if rec.behind else ""
    ended = "" if rec.all_ended else f"; not every UAV ended within {rec.end_grace_s:.0f} s of the Stop"
    print(
        f"recorder: {writer.records} records, {rec.gaps} sequence gaps, {inbox.n_rejected} rejected"
        f"{inbox.by_reason()}"
        f"{behind}{ended}; min inter-swarm distance {d} m; wrote {cfg.out_dir}",
        file=sys.stderr,
    )
    return 0


def _take(rec: Recording, inbox: Inbox, batch: list[Sample], ours: str) -> bool:
    """Record what arrived (`batch`, not our own metrics), flush it; whether the run is over (then
    the last record, `Rejected`, is written too). Raises `LogWriteError`."""
    if batch:
        rec.received(time.monotonic())
    for sample in batch:
        if sample.key.startswith(ours):
            continue
        msg = inbox.accept(sample.key, sample.payload)
        if msg is not None:
            rec.add(sample.key, sample.payload, msg)
    if batch:
        rec.writer.flush()
    finished = rec.finished(time.monotonic())
    if finished:
        rec.end()
        rec.writer.append(msgspec.msgpack.encode(Rejected(dict(inbox.rejected))))
        rec.writer.flush()
    return finished


def metrics_message(rec: Recording, inbox: Inbox, seq: int) -> Metrics:
    rec.flush_metrics()
    snap = rec.metrics.snapshot()
    k = rec.completed
    values = {
        key: val
        for key, val in snap.items()
        if (isinstance(val, (int, float)) and not isinstance(val, bool)) or val is None
    }
    return Metrics(
        v=SCHEMA_VERSION,
        run_id=rec.run_id,
        sender=RECORDER_ID,
        seq=seq,
        tick=k,
        t=k * rec.scenario.params.dt,
        n_live=rec.n_live,
        min_inter_swarm_m=snap.get("min_inter_swarm_distance_m"),
        min_intra_swarm_m=snap.get("min_intra_swarm_distance_m"),
        gaps=rec.gaps,
        rejected=inbox.n_rejected,
        values=values,
    )


async def run_recorder(cfg: RecorderConfig, *, watch_parent: bool = False) -> int:
    return await run_service("recorder", lambda: record_run(cfg), watch_parent=watch_parent)


def print_report(out_dir: Path, *, plots: bool, prog: str, figures: FigureOptions | None = None) -> int:
    """Rebuild `out_dir` from its recording (`report_dir`) and print the summary; the exit code
    (2 with a one-line error starting with `prog` if the folder has nothing to rebuild from)."""
    from zenswarm.analysis.outputs import summary_line

    try:
        metrics = report_dir(out_dir, plots=plots, figures=figures)
    except (FileNotFoundError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    warning = recording_warning(metrics)
    if warning is not None:
        print(f"{prog}: {warning}", file=sys.stderr)
    print(summary_line(metrics))
    print(f"wrote {out_dir}/")
    return 0
