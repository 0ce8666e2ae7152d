"""What a recording costs and what reading a damaged one costs: `states.log` of a whole paper-4 run.

Usage: ``python -m benchmarks.recording [--flips K] [--repeat R] [--out FILE]``

Writes a synthetic recording of paper-4 as the recorder would (a `Received` record, 9 states and a
tick per tick, through `LogWriter`, flushed per tick), then reads it back with `read_log`: whole,
with K bytes flipped at seeded random places (each costs the record it hits; the reader
resynchronises on the next sync marker), and the same records in the former format 1 (no marker:
resync scans byte by byte) with the same flips. Prints the figures (medians of R) and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from zenswarm import keys
from zenswarm.analysis.recorder import MAGIC, MAGIC_V1, LogWriter, Recording, read_log
from zenswarm.engine import simulate
from zenswarm.messages import SCHEMA_VERSION, Tick, UavState, encode
from zenswarm.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER_4 = ROOT / "scenarios" / "paper-4.toml"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "recording.json"
RUN = "bench"


def write_recording(path: Path) -> tuple[int, float]:
    """The recording of paper-4's engine run at `path`; (records, seconds spent writing)."""
    sc = load_scenario(PAPER_4)
    traj = simulate(sc)
    rec = Recording(LogWriter(path), sc, RUN, "lockstep")
    began = time.perf_counter()
    for k in range(traj.steps + 1):
        rec.received(float(k))
        for n, u in enumerate(sc.uavs):
            p, v = traj.position[k, n].tolist(), traj.velocity[k, n].tolist()
            if p[0] != p[0]:  # NaN: the swarm has left
                continue
            s = UavState(
                v=SCHEMA_VERSION, run_id=RUN, sender=u.id, seq=k, tick=k, t=k * sc.params.dt,
                swarm=u.swarm, uav_type=u.uav_type, pos=tuple(p), vel=tuple(v), goal=u.target,
            )  # fmt: skip
            rec.add(keys.state(RUN, u.swarm, u.id), encode(s), s)
        tk = Tick(v=SCHEMA_VERSION, run_id=RUN, sender="clock", seq=k, tick=k + 1, t=(k + 1) * sc.params.dt,
                  mode="lockstep", n_states=len(sc.uavs))  # fmt: skip
        rec.add(keys.tick(RUN), encode(tk), tk)
        rec.writer.flush()
    rec.writer.close()
    return rec.writer.records, time.perf_counter() - began


def as_format_1(data: bytes) -> bytes:
    """The same records without their sync markers (format 1)."""
    out, pos = bytearray(MAGIC_V1), len(MAGIC)
    while pos < len(data):
        size = 12 + int.from_bytes(data[pos + 4 : pos + 8], "little")
        out += data[pos + 4 : pos + size]
        pos += size
    return bytes(out)


def flipped(data: bytes, k: int, seed: int = 0) -> bytes:
    out = bytearray(data)
    for pos in random.Random(seed).sample(range(16, len(data)), k):
        out[pos] ^= 0x5A
    return bytes(out)


def time_read(path: Path, data: bytes, repeat: int) -> dict[str, Any]:
    path.write_bytes(data)
    times, log = [], None
    for _ in range(repeat):
        began = time.perf_counter()
        log = read_log(path)
        times.append(time.perf_counter() - began)
    assert log is not None
    return {
        "seconds": statistics.median(times),
        "messages": len(log.messages),
        "losses": len(log.losses),
        "lost_bytes": sum(x.size for x in log.losses),
        "lost_records": sum(x.records for x in log.losses),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.recording", description=__doc__.split("\n\n")[0])
    ap.add_argument("--flips", type=int, default=100, help="bytes flipped in the damaged copies")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "states.log"
        records, write_s = write_recording(path)
        data = path.read_bytes()
        v1 = as_format_1(data)
        reads = {
            "format 2, whole": time_read(path, data, args.repeat),
            f"format 2, {args.flips} bytes flipped": time_read(path, flipped(data, args.flips), args.repeat),
            "format 1, whole": time_read(path, v1, args.repeat),
            f"format 1, {args.flips} bytes flipped": time_read(path, flipped(v1, args.flips), args.repeat),
        }
    overhead = len(data) / len(v1) - 1
    result = {
        "scenario": "paper-4",
        "records": records,
        "bytes": len(data),
        "bytes_format_1": len(v1),
        "marker_overhead": overhead,
        "write_records_per_s": records / write_s,
        "reads": reads,
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
    }
    print(
        f"paper-4 recording: {records} records, {len(data) / 1e6:.2f} MB "
        f"(+{100 * overhead:.1f} % for the sync markers); "
        f"recorded (Recording.add: log and bookkeeping) at {records / write_s / 1e3:.0f} k records/s"
    )
    for name, r in reads.items():
        print(
            f"read {name}: {r['seconds'] * 1e3:.0f} ms, {r['messages']} messages, "
            f"{r['losses']} losses, {r['lost_records']} records / {r['lost_bytes']} bytes lost"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
