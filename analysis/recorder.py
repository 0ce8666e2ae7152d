"""The recorder: every message of a run appended to `states.log`, running metrics on the bus, and
at the end the same outputs as `zenswarm simulate` (metrics.json, trajectory.npz, figures).

Recording format (`states.log`, append-only, crash-consistent)::

    b"ZSWLOG1\\n"                                   magic, once
    repeat: u32 length (LE) | u32 crc32 (LE) | payload   one record per message

The first record's payload is a `LogHeader` (scenario facts and params); the others are the wire
messages exactly as received (msgpack, after validation), each batch of them preceded by a
`Received` record (the recorder's monotonic wall time when it took the batch: the arrival times
behind the realtime figures). Records are only ever appended. The
recorder takes what arrived every `BATCH_PERIOD_S` (at once for a control message) and flushes each
batch to the OS, so a crash (even kill -9) loses at most the messages of the last 20 ms; a torn
or corrupt last record (short length or bad CRC) is detected and ignored on read, and everything
before it is kept.
"""

from __future__ import annotations

import math
import os
import struct
import sys
import time
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Final

import msgspec
import numpy as np

from zenswarm import keys
from zenswarm.analysis.running_metrics import RunningMetrics
from zenswarm.bus import Bus
from zenswarm.lifecycle import run_service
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

MAGIC: Final = b"ZSWLOG1\n"
LOG_FILE: Final = "states.log"
_FRAME: Final = struct.Struct("<II")
RECORDER_ID: Final = "recorder"
METRICS_PERIOD_S = 0.25
"""Minimum wall time between two published `Metrics` (the snapshot costs O(N²))."""
BATCH_PERIOD_S = 0.02
"""Wall time between two takes of what arrived (a control message is taken at once). Waking once
per batch, not once per tick, is what keeps the recorder cheap at high tick rates."""
MAX_PENDING_TICKS = 256
"""Complete ticks the recorder batches for the running metrics (it also feeds them at every publication)."""
END_GRACE_S = 2.0
"""After the clock's Stop: how long the recorder waits for the UAVs' last states and final stats."""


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


_LOG_DECODER: Final = msgspec.msgpack.Decoder(LogHeader | Received | Rejected | Message)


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


def read_header(path: Path) -> LogHeader | None:
    """The header record of a `states.log` (the first record), without reading the rest."""
    with open(path, "rb") as fh:
        if fh.read(len(MAGIC)) != MAGIC:
            raise ValueError(f"{path}: not a zenswarm recording (bad magic)")
        frame = fh.read(_FRAME.size)
        if len(frame) < _FRAME.size:
            return None
        length, crc = _FRAME.unpack(frame)
        payload = fh.read(length)
    if len(payload) < length or zlib.crc32(payload) != crc:
        return None
    try:
        rec = _LOG_DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    return rec if isinstance(rec, LogHeader) else None


class LogWriter:
    """Appends framed records; `flush()` hands them to the OS (survives a process crash)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        fresh = not path.exists() or path.stat().st_size == 0
        self._fh: BinaryIO = open(path, "ab")  # noqa: SIM115 (closed in close())
        if fresh:
            self._fh.write(MAGIC)
        self.records = 0

    def append(self, payload: bytes) -> None:
        self._fh.write(_FRAME.pack(len(payload), zlib.crc32(payload)) + payload)
        self.records += 1

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()


@dataclass
class LogContents:
    header: LogHeader | None
    messages: list[Message]
    torn: bool  # the last record was incomplete or corrupt (ignored)
    received: list[float] = field(default_factory=list)  # per message: its batch's wall time, or NaN
    rejected: dict[str, int] | None = None  # what the recorder dropped, by reason (None: not said)


def read_log(path: Path) -> LogContents:
    """All intact records of a `states.log`; a torn tail is reported, not raised."""
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise ValueError(f"{path}: not a zenswarm recording (bad magic)")
    pos, header, messages, torn = len(MAGIC), None, [], False
    received: list[float] = []
    rejected: dict[str, int] | None = None
    wall = math.nan
    while pos < len(data):
        if pos + _FRAME.size > len(data):
            torn = True
            break
        length, crc = _FRAME.unpack_from(data, pos)
        start, end = pos + _FRAME.size, pos + _FRAME.size + length
        payload = data[start:end]
        if end > len(data) or zlib.crc32(payload) != crc:
            torn = True
            break
        try:
            rec = _LOG_DECODER.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError):
            torn = True
            break
        if isinstance(rec, LogHeader):
            header = rec
        elif isinstance(rec, Received):
            wall = rec.wall
        elif isinstance(rec, Rejected):
            rejected = dict(rec.counts)
        else:
            messages.append(rec)
            received.append(wall)
        pos = end
    return LogContents(header, messages, torn, received, rejected)


def trajectory_from_log(path: Path | LogContents) -> Trajectory:
    """Rebuild the run's `Trajectory` from a recording (rows NaN where a UAV had no state)."""
    log = read_log(path) if isinstance(path, Path) else path
    h = log.header
    if h is None:
        raise ValueError(f"{path}: no header record")
    params = msgspec.json.decode(h.params_json.encode(), type=Params)
    row = {u: n for n, u in enumerate(h.ids)}
    states = [m for m in log.messages if isinstance(m, UavState) and m.sender in row and m.tick >= 0]
    steps = max((s.tick for s in states), default=0)
    n = len(h.ids)
    position = np.full((steps + 1, n, 3), np.nan)
    velocity = np.full((steps + 1, n, 3), np.nan)
    seen: set[tuple[int, str]] = set()
    for s in states:  # the first state of a (tick, UAV) wins, as in the Inbox
        if s.tick < 0 or (s.tick, s.sender) in seen:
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


def finalize(out_dir: Path, *, plots: bool = True) -> dict[str, Any]:
    """Write metrics.json, trajectory.npz (and figures) from `out_dir/states.log`; a realtime run's
    metrics get a `realtime` section and its figures `realtime.png` (`analysis.realtime`)."""
    from zenswarm.analysis.outputs import write_outputs
    from zenswarm.analysis.realtime import realtime_section

    log = read_log(Path(out_dir) / LOG_FILE)
    traj = trajectory_from_log(log)
    realtime = None
    if log.header is not None and log.header.mode == "realtime":
        realtime = realtime_section(log.messages, log.received, traj)
    info = run_info(log.header)
    if log.rejected is not None:
        info["rejected"] = dict(sorted(log.rejected.items()))
    return write_outputs(traj, Path(out_dir), plots=plots, run_info=info, realtime=realtime)


def report_dir(out_dir: Path, *, plots: bool = True) -> tuple[dict[str, Any], bool]:
    """Rebuild `out_dir`'s metrics.json, trajectory.npz and figures from its recording.

    A folder written by `zenswarm launch` holds `states.log` (every message as recorded); the
    outputs are rebuilt from it, so this also completes the outputs of a run that crashed. A folder
    with only a trajectory.npz (from `zenswarm simulate`) is re-rendered from that. Returns the
    metrics and whether the log ended in a torn record (ignored); raises FileNotFoundError or
    ValueError for a folder that is not a run folder.
    """
    log = Path(out_dir) / LOG_FILE
    if log.is_file():
        torn = read_log(log).torn
        return finalize(out_dir, plots=plots), torn
    from zenswarm.analysis.outputs import render_report

    return render_report(out_dir, plots=plots), False


@dataclass
class Recording:
    """The recorder's bookkeeping, bus-free: log every message, detect sequence gaps, feed
    `RunningMetrics` once a tick is complete.

    Tick k is complete when no state of it can still come: every UAV has sent a state of tick k or
    later, or has ended (`Left`, `Lost`, or its final `UavStats`). A UAV publishes its states in
    tick order on one link, so a newer state means it will never send one of k (realtime: it
    coasted through k). The running metrics thus see exactly the states the log holds, and the
    live figures agree with metrics.json, which is rebuilt from the log; `end()` completes the
    rest when the run is over."""

    writer: LogWriter
    scenario: Scenario
    run_id: str
    mode: Mode
    metrics: RunningMetrics = field(init=False)
    gaps: int = 0
    completed: int = -1  # last complete tick (fed to `metrics` by `flush_metrics`)
    stop: Stop | None = None
    _seq: dict[str, int] = field(default_factory=dict)
    _by_tick: dict[int, list[UavState]] = field(default_factory=lambda: defaultdict(list))
    _newest: dict[str, int] = field(default_factory=dict)  # UAV -> tick of its newest state
    _ended: set[str] = field(default_factory=set)  # UAVs that left, were lost or sent final stats
    stop_at: float | None = None  # wall time [s] the clock's Stop was taken
    behind: int = 0  # states that came after their tick was fed to the metrics (0 if links are FIFO)
    n_live: int = 0  # UAV states in the last completed tick
    _ranks: dict[str, tuple[tuple[int, int | str], ...]] = field(default_factory=dict)
    _pending: list[tuple[int, list[UavState]]] = field(default_factory=list)  # complete, not yet fed

    def __post_init__(self) -> None:
        sc = self.scenario
        self.metrics = RunningMetrics(
            sc.params,
            scenario=sc.name,
            engine=f"zenoh-{self.mode}",
            targets={u.id: u.target for u in sc.uavs},
            labels=sc.labels,
        )
        self.writer.append(encode_header(header_of(sc, self.run_id, self.mode)))

    def _rank(self, state: UavState) -> tuple[tuple[int, int | str], ...]:
        key = self._ranks.get(state.sender)
        if key is None:
            key = self._ranks[state.sender] = natural_key(state.sender)
        return key

    def add(self, key: str, payload: bytes, msg: Message) -> list[int]:
        """Record one validated message; returns the ticks that became complete."""
        self.writer.append(payload)
        expected = self._seq.get(key)
        if expected is not None and msg.seq != expected:
            self.gaps += 1
            print(f"recorder: sequence gap on {key}: expected {expected}, got {msg.seq}", file=sys.stderr)
        self._seq[key] = msg.seq + 1
        match msg:
            case UavState():
                if msg.tick <= self.completed:
                    self.behind += 1  # kept in the log; warned about at the end
                else:
                    self._by_tick[msg.tick].append(msg)
                self._newest[msg.sender] = max(msg.tick, self._newest.get(msg.sender, -1))
            case Left():
                if msg.reason == "arrived":
                    self.metrics.record_arrival(msg.swarm, (msg.tick - 1) * self.scenario.params.dt)
                self._ended.add(msg.sender)
            case Lost():
                self._ended.add(msg.uav_id)
            case UavStats() if msg.final:
                self._ended.add(msg.sender)
            case Stop():
                self.stop = msg
                self.stop_at = time.monotonic()
            case _:
                pass
        return self._complete()

    def received(self, wall: float) -> None:
        """The messages added next were taken at `wall` [s, monotonic] (a `Received` record)."""
        self.writer.append(msgspec.msgpack.encode(Received(wall)))

    @property
    def all_ended(self) -> bool:
        """Every UAV of the scenario left, was lost or sent its final stats: nothing more comes."""
        return self._ended >= set(self.scenario.ids)

    def finished(self, now: float) -> bool:
        """The clock stopped and every UAV ended, or `END_GRACE_S` passed since the Stop."""
        return self.stop_at is not None and (self.all_ended or now - self.stop_at >= END_GRACE_S)

    def end(self) -> list[int]:
        """The run is over: complete every tick still open (what did not come never will), up to
        the last one with a state, as `trajectory_from_log` does."""
        return self._complete(upto=max(self._by_tick, default=self.completed))

    def _watermark(self) -> int:
        """The newest tick no state can still come for."""
        waiting = [self._newest.get(u, -1) for u in self.scenario.ids if u not in self._ended]
        if waiting:
            return min(waiting)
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


async def record_run(cfg: RecorderConfig) -> int:
    """Record until the clock's `Stop`, then write the outputs; exit code 0."""
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    writer = LogWriter(cfg.out_dir / LOG_FILE)
    rec = Recording(writer, cfg.scenario, cfg.run_id, cfg.mode)
    inbox = Inbox(cfg.run_id, Roster.of(cfg.scenario))
    metrics_key = keys.metrics(cfg.run_id, RECORDER_ID)
    seq = 0
    last_pub = -1e9
    try:
        async with Bus(cfg.connect) as bus:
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
                if batch:
                    rec.received(time.monotonic())
                for sample in batch:
                    if sample.key.startswith(ours):
                        continue
                    msg = inbox.accept(sample.key, sample.payload)
                    if msg is None:
                        continue
                    rec.add(sample.key, sample.payload, msg)
                if batch:
                    writer.flush()
                now = time.monotonic()
                finished = rec.finished(now)
                if finished:
                    rec.end()
                if rec.completed >= 0 and (now - last_pub >= METRICS_PERIOD_S or finished):
                    bus.publish(metrics_key, encode(metrics_message(rec, inbox, seq)))
                    seq, last_pub = seq + 1, now
                if finished:
                    writer.append(msgspec.msgpack.encode(Rejected(dict(inbox.rejected))))
                    break
    finally:
        writer.close()
    assert rec.stop is not None
    summary = finalize(cfg.out_dir, plots=cfg.plots)
    d = summary.get("min_inter_swarm_distance_m")
    behind = f", {rec.behind} states after their tick was complete" if rec.behind else ""
    ended = "" if rec.all_ended else f"; not every UAV ended within {END_GRACE_S:.0f} s of the Stop"
    print(
        f"recorder: {writer.records} records, {rec.gaps} sequence gaps, {inbox.n_rejected} rejected"
        f"{inbox.by_reason()}"
        f"{behind}{ended}; min inter-swarm distance {d} m; wrote {cfg.out_dir}",
        file=sys.stderr,
    )
    return 0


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


def print_report(out_dir: Path, *, plots: bool, prog: str) -> int:
    """Rebuild `out_dir` from its recording (`report_dir`) and print the summary; the exit code
    (2 with a one-line error starting with `prog` if the folder has nothing to rebuild from)."""
    from zenswarm.analysis.outputs import summary_line

    try:
        metrics, torn = report_dir(out_dir, plots=plots)
    except (FileNotFoundError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    if torn:
        print(f"{prog}: note: {out_dir / LOG_FILE} ends in a torn record (ignored)", file=sys.stderr)
    print(summary_line(metrics))
    print(f"wrote {out_dir}/")
    return 0
