"""Hostile traffic on the bus: during a lockstep launch (real router on a free loopback port, real
processes) a fuzzer process publishes 12,860 random and mutated payloads on the run's state,
tick and control keys (100 of them on another run's keys, which reach none of this run's
processes). Nothing crashes, the trajectory is `zenswarm simulate`'s bit for
bit, the recorder's `rejected` counts account for the flood, and the UAVs' memory stays bounded.

What the counts can say: every payload of the flood is built to be rejected (a mutation that a
receiver could accept, such as a bit flip that turns a state's tick into a later one of the run,
is not sent). For most of them the reason does not depend on when they reach the recorder
(malformed, schema_version, wrong_run, wrong_type, sender_mismatch, nonfinite, unknown_sender,
wrong_member, wrong_role, unknown_key, tick_past below 0, tick_future beyond the run, tick_window,
bad_tick, a second Start); per reason the recorder counts at least those. The rest (replayed states, bit
flips, too fast or jumping states near the current tick) are dropped as duplicate, tick_past,
tick_future, too_fast, jump or anything a flipped bit makes them, depending on the recorder's
current tick when they arrive: they are counted only in the total, which is exact (a clean run
rejects nothing, and the fuzzer waits until the recorder's live count has seen all of them).

`python -m tests.test_bus_fuzz ENDPOINT RUN_ID SCENARIO OUT REPORT` runs the fuzzer alone (start it
before the launch: it says "subscribed" once it will hear the run's Start).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
import re
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zenoh

from tests.conftest import ROOT, child_env
from tests.helpers import with_t_max
from zenswarm import keys
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.bus import Bus
from zenswarm.messages import (
    DECODER,
    SCHEMA_VERSION,
    Joined,
    Metrics,
    Start,
    Stop,
    Tick,
    UavState,
    UavStats,
    encode,
)
from zenswarm.scenario import load_scenario

pytestmark = pytest.mark.zenoh

LAUNCH_ARGS = ("--mode", "lockstep", "--no-plots", "--insecure")
"""Every flag of the fuzzed launch. `--insecure`: the fuzzer is a plain client that the router's
ACL would otherwise keep off every key, and this test is about what the decoders survive."""
T_MAX_S = 400.0
"""The fuzzed run: t1 (two swarms head-on, one UAV each) with end points 800 m farther out, until
both arrive at 314 s: 3,142 ticks, long enough for the flood on a loaded host (t1 itself, 1,542
ticks, once ended before the recorder had counted all of it)."""
FLOOD: dict[str, int] = {
    "random_bytes": 2000,
    "truncated": 1000,
    "wrong_tag": 600,
    "unknown_tag": 200,
    "schema_version": 600,
    "nonfinite": 800,
    "tick_past": 600,
    "tick_future": 600,
    "tick_key": 800,
    "phantom": 2000,
    "wrong_member": 200,
    "replayed_state": 500,
    "replayed_control": 300,
    "bit_flip": 1500,
    "huge": 60,
    "wrong_run": 300,
    "unknown_key": 300,
    "implausible": 400,
    "other_run": 100,
}
"""Payloads per kind (12,860 in all; the builders are `_Fuzzer.<kind>`), sent in four rounds:
half of the small ones, the other half, then half of the huge ones (1 MiB each, 10 ms apart),
the other half."""
HUGE_PACE_S = 0.01
MAX_REPEAT_KB = 8 * 1024
"""A UAV's resident memory after the second round of huge payloads over after the first. The
first raises the high-water mark of its buffers (zenoh's and the allocator's: 20-45 MiB); the
second, 30 MiB more of them, must fit in what is there (a process that kept them would grow by
30 MiB). Retention of the small payloads (12,800 × ~150 bytes), or of a few hundred bytes per
distinct key, is below what RSS can tell from zenoh's own bookkeeping (a bare client grows by
~1.4 MiB per 3,000 new keys): the per-sender, per-key and per-tick tables are bounded by
construction and tested directly (tests/test_inbox_rules.py and the like)."""
MAX_GROWTH_KB = 96 * 1024
"""... and after the whole flood over before it."""


def fuzz_scenario(folder: Path) -> Path:
    """The fuzzed run's scenario file, in `folder`."""
    path = with_t_max(ROOT / "scenarios" / "t1.toml", T_MAX_S, folder)
    text = path.read_text().replace("[800.0, 0.0, 0.0]", "[1600.0, 0.0, 0.0]")
    path.write_text(text.replace("[-400.0, 0.0, 0.0]", "[-1200.0, 0.0, 0.0]"))
    return path


def launch_command(scenario: Path, out: Path, *extra: str) -> list[str]:
    """The fuzzed launch: `zenswarm launch SCENARIO --out OUT` with `LAUNCH_ARGS` and `extra`."""
    return [
        sys.executable,
        "-m",
        "zenswarm.cli",
        "launch",
        str(scenario),
        "--out",
        str(out),
        *LAUNCH_ARGS,
        *extra,
    ]


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for pid {pid}")


# -- the fuzzer (a separate process) ---------------------------------------------------------------
class _Fuzzer:
    """Builds the flood from what it hears: the newest real state per UAV, the run's ticks and Start.

    Each builder returns (key, payload, reason): `reason` is the recorder's drop reason when it
    does not depend on the recorder's current tick, None when it does; None as a whole when the
    mutation could be accepted somewhere (it is not sent)."""

    def __init__(self, run_id: str, total: int, seed: int = 0) -> None:
        self.run_id = run_id
        self.root = keys.run_root(run_id)
        self.total = total  # the run's last possible tick
        self.rng = random.Random(seed)
        self.states: dict[str, tuple[str, UavState, bytes]] = {}  # uav -> (key, state, payload)
        self.ticks: list[bytes] = []
        self.start: bytes | None = None
        self.now = 0
        self.recorder_rejected = 0
        self.stopped = False

    def hear(self, key: str, payload: bytes) -> None:
        try:
            msg = DECODER.decode(payload)
        except msgspec.MsgspecError:
            return
        match msg:
            case UavState():
                self.states[msg.sender] = (key, msg, payload)
            case Tick():
                self.now = max(self.now, msg.tick)
                self.ticks = [*self.ticks[-50:], payload]
            case Start():
                self.start = payload
            case Metrics():
                self.recorder_rejected = max(self.recorder_rejected, msg.rejected)
            case Stop():
                self.stopped = True
            case _:
                pass

    # helpers
    def _real(self) -> tuple[str, UavState, bytes]:
        return self.states[self.rng.choice(sorted(self.states))]

    def _head(self, sender: str, tick: int) -> dict[str, object]:
        return {
            "v": SCHEMA_VERSION,
            "run_id": self.run_id,
            "sender": sender,
            "seq": 0,
            "tick": tick,
            "t": 0.1 * tick,
        }

    def _garbage(self, n: int) -> bytes:
        while True:
            data = self.rng.randbytes(n)
            try:
                msgspec.msgpack.decode(data)
            except msgspec.DecodeError:
                return data  # (bytes that happen to be msgpack are drawn again)

    def _any_key(self) -> str:
        key, _, _ = self._real()
        return self.rng.choice([key, keys.tick(self.run_id), keys.control(self.run_id, "clock", "clock")])

    def _could_pass(self, key: str, payload: bytes, original: UavState) -> bool:
        """Whether a mutated state might be accepted: a finite state of the run, of its sender on
        its key, at another tick of the run."""
        try:
            s = DECODER.decode(payload)
        except msgspec.MsgspecError:
            return False
        return (
            isinstance(s, UavState)
            and (s.v, s.run_id, s.sender, s.swarm)
            == (SCHEMA_VERSION, self.run_id, original.sender, original.swarm)
            and all(math.isfinite(x) for x in (s.t, *s.pos, *s.vel, *s.goal))
            and s.tick != original.tick
            and -1 < s.tick <= self.total + 10
        )

    # the builders, one per kind of FLOOD
    def random_bytes(self) -> tuple[str, bytes, str | None]:
        return self._any_key(), self._garbage(self.rng.randrange(0, 300)), "malformed"

    def truncated(self) -> tuple[str, bytes, str | None]:
        key, _, payload = self._real()
        return key, payload[: self.rng.randrange(0, len(payload))], "malformed"

    def wrong_tag(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        head = self._head(s.sender, s.tick)
        msg = self.rng.choice(
            [
                Tick(**head, mode="lockstep", n_states=2),  # type: ignore[arg-type]
                Joined(**head, swarm=s.swarm),  # type: ignore[arg-type]
                Stop(**head, reason="t_max"),  # type: ignore[arg-type]
            ]
        )
        where = self.rng.choice([key, keys.stats(self.run_id, s.sender)])
        if self.rng.random() < 0.3:  # a state or a Stop on a UAV's own control key
            msg = self.rng.choice([s, Stop(**head, reason="t_max")])  # type: ignore[arg-type]
            where = keys.control(self.run_id, "uav", s.sender)
        return where, encode(msg), "wrong_type"

    def unknown_tag(self) -> tuple[str, bytes, str | None]:
        key, _, payload = self._real()
        return key, payload.replace(b"\xa5state", b"\xa5stata", 1), "malformed"

    def schema_version(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        v = self.rng.choice([0, 2, 3, 2**31])
        if self.rng.random() < 0.5:  # another version's layout: one field more
            raw = msgspec.msgpack.decode(encode(s))
            return key, msgspec.msgpack.encode(["state", v, *raw[2:], "extra"]), "schema_version"
        return key, encode(msgspec.structs.replace(s, v=v)), "schema_version"

    def nonfinite(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        bad = self.rng.choice([math.nan, math.inf, -math.inf])
        field = self.rng.choice(["pos", "vel", "goal", "t"])
        if field == "t":
            return key, encode(msgspec.structs.replace(s, t=bad)), "nonfinite"
        vec = list(getattr(s, field))
        vec[self.rng.randrange(3)] = bad
        return key, encode(msgspec.structs.replace(s, **{field: tuple(vec)})), "nonfinite"

    def tick_past(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        return key, encode(msgspec.structs.replace(s, tick=-self.rng.randrange(1, 2**62))), "tick_past"

    def tick_future(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        tick = self.rng.randrange(self.total + 10**6, 2**62)
        return key, encode(msgspec.structs.replace(s, tick=tick)), "tick_future"

    def tick_key(self) -> tuple[str, bytes, str | None]:
        """Ticks of the past or far future, of the wrong mode or state count, of another sender."""
        head = self._head(keys.CLOCK_ID, self.rng.choice([0, -5, self.now - 3, self.total + 10**6]))
        fields: dict[str, object] = {"mode": "lockstep", "n_states": 1}
        reason = "tick_window"
        pick = self.rng.random()
        if pick < 0.2:
            head["tick"], fields["mode"], reason = self.now + 1, "realtime", "bad_tick"
        elif pick < 0.4:
            head["tick"], fields["n_states"], reason = self.now + 1, 99, "bad_tick"
        elif pick < 0.5:
            head["tick"], head["sender"], reason = self.now + 1, "ghost", "sender_mismatch"
        elif pick < 0.6 and self.ticks:  # a replay of a real tick
            return keys.tick(self.run_id), self.rng.choice(self.ticks), "tick_window"
        return keys.tick(self.run_id), encode(Tick(**head, **fields)), reason  # type: ignore[arg-type]

    def phantom(self) -> tuple[str, bytes, str | None]:
        _, s, _ = self._real()
        ghost = f"ghost{self.rng.randrange(10**9)}"
        head = self._head(ghost, s.tick)
        pick = self.rng.random()
        if pick < 0.4:  # a state of a UAV the scenario does not have, on its own key
            msg = msgspec.structs.replace(s, sender=ghost)
            return keys.state(self.run_id, s.swarm, ghost), encode(msg), "unknown_sender"
        if pick < 0.55:
            return (
                keys.control(self.run_id, "uav", ghost),
                encode(Joined(**head, swarm="A")),
                "unknown_sender",
            )  # type: ignore[arg-type]
        if pick < 0.7:
            stats = UavStats(**head, decisions=1, stale_decisions=0, stale_ages={}, coasted=0)  # type: ignore[arg-type]
            return keys.stats(self.run_id, ghost), encode(stats), "unknown_sender"
        if pick < 0.8:  # the clock's messages from another clock, or from the recorder
            msg2 = Stop(**head, reason="t_max")  # type: ignore[arg-type]
            role = self.rng.choice(["clock", "recorder", "launcher"])
            return keys.control(self.run_id, role, ghost), encode(msg2), "wrong_role"  # type: ignore[arg-type]
        # a real UAV's key, another sender
        key, _, _ = self._real()
        return key, encode(msgspec.structs.replace(s, sender=ghost)), "sender_mismatch"

    def wrong_member(self) -> tuple[str, bytes, str | None]:
        _, s, _ = self._real()
        other = "B" if s.swarm == "A" else "A"
        msg = msgspec.structs.replace(s, swarm=other)
        return keys.state(self.run_id, other, s.sender), encode(msg), "wrong_member"

    def replayed_state(self) -> tuple[str, bytes, str | None]:
        key, _, payload = self._real()
        return key, payload, None  # duplicate, or tick_past once the recorder's window moved on

    def replayed_control(self) -> tuple[str, bytes, str | None]:
        assert self.start is not None
        return keys.control(self.run_id, "clock", keys.CLOCK_ID), self.start, "duplicate"

    def bit_flip(self) -> tuple[str, bytes, str | None] | None:
        key, s, payload = self._real()
        flipped = bytearray(payload)
        for _ in range(self.rng.choice([1, 1, 1, 2, 8])):
            flipped[self.rng.randrange(len(flipped))] ^= 1 << self.rng.randrange(8)
        if self._could_pass(key, bytes(flipped), s):
            return None
        return key, bytes(flipped), None

    def huge(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        if self.rng.random() < 0.25:  # a state whose swarm label is a mebibyte long
            return key, encode(msgspec.structs.replace(s, swarm="A" * (1 << 20))), "sender_mismatch"
        return self._any_key(), self._garbage(1 << 20), "malformed"

    def wrong_run(self) -> tuple[str, bytes, str | None]:
        key, s, _ = self._real()
        return key, encode(msgspec.structs.replace(s, run_id="another-run")), "wrong_run"

    def unknown_key(self) -> tuple[str, bytes, str | None]:
        key, _, payload = self._real()
        where = self.rng.choice(
            [
                f"{self.root}/bogus/{self.rng.randrange(1000)}",
                f"{key}/extra",
                f"{self.root}/alive/uav/a1",
                f"{self.root}/clock/tick/x",
            ]
        )
        return where, payload, "unknown_key"

    def implausible(self) -> tuple[str, bytes, str | None]:
        """States of a tick the recorder may not have yet: too fast, or too far from the last."""
        key, s, _ = self._real()
        tick = s.tick + self.rng.randrange(0, 3)
        if self.rng.random() < 0.5:
            msg = msgspec.structs.replace(s, tick=tick, vel=(1e4, 0.0, 0.0))
        else:
            msg = msgspec.structs.replace(s, tick=tick, pos=(s.pos[0] + 1e5, s.pos[1], s.pos[2]))
        return key, encode(msg), None

    def other_run(self) -> tuple[str, bytes, str | None]:
        """Keys of another run: the run's processes never subscribed to them (not counted)."""
        key, _, payload = self._real()
        return key.replace(self.root, keys.run_root("another-run"), 1), payload, "(not received)"


async def fuzz(endpoint: str, run_id: str, scenario: Path, out: Path, report: Path) -> None:
    """Flood run `run_id` once it has flown 10 ticks; write what was sent and the UAVs' RSS."""
    sc = load_scenario(scenario)
    fz = _Fuzzer(run_id, sc.params.max_steps)
    sent: Counter[str] = Counter()  # exact reasons
    kinds: Counter[str] = Counter()
    uncertain = skipped = 0
    async with Bus(endpoint) as bus:
        sub = bus.subscribe(f"{fz.root}/**", remote_only=True)
        print("subscribed", flush=True)  # (the launch may start: we hear its Start)

        def hear() -> None:
            for sample in sub.pending():
                fz.hear(sample.key, sample.payload)

        deadline = time.monotonic() + 60
        while (
            fz.now < 10 or len(fz.states) < len(sc.ids) or fz.start is None
        ):  # (subscribed before the launch)
            sample = await sub.next(max(0.1, deadline - time.monotonic()))
            fz.hear(sample.key, sample.payload)
        pids = json.loads((out / "pids.json").read_text())
        uavs = {u: pids[f"uav-{u}"] for u in sc.ids}
        started_at, start_tick = time.monotonic(), fz.now
        plan = [kind for kind, n in FLOOD.items() if kind != "huge" for _ in range(n)]
        fz.rng.shuffle(plan)
        huge = ["huge"] * (FLOOD["huge"] // 2)
        rounds = [plan[::2], plan[1::2], huge, huge]
        put = bus.session.put
        block = zenoh.CongestionControl.BLOCK
        rss = [{u: rss_kb(pid) for u, pid in uavs.items()}]
        counted = 0
        for round_ in rounds:
            for n, kind in enumerate(round_):
                if n % 200 == 0:
                    hear()
                    await asyncio.sleep(0)
                builder: Callable[[], tuple[str, bytes, str | None] | None] = getattr(fz, kind)
                item = builder()
                while item is None:  # (a bit flip that a receiver might accept: flip again)
                    skipped += 1
                    item = builder()
                key, payload, reason = item
                put(key, payload, congestion_control=block)
                kinds[kind] += 1
                if reason is None:
                    uncertain += 1
                else:
                    sent[reason] += 1
                counted += reason != "(not received)"
                if kind == "huge":
                    await asyncio.sleep(HUGE_PACE_S)
            deadline = time.monotonic() + 30
            while fz.recorder_rejected < counted and not fz.stopped and time.monotonic() < deadline:
                with contextlib.suppress(TimeoutError):
                    sample = await sub.next(0.5)
                    fz.hear(sample.key, sample.payload)
                hear()
            rss.append({u: rss_kb(pid) for u, pid in uavs.items()})
        flood_s, flood_ticks = time.monotonic() - started_at, fz.now - start_tick
    report.write_text(
        json.dumps(
            {
                "exact": dict(sent),
                "uncertain": uncertain,
                "counted": counted,
                "kinds": dict(kinds),
                "redrawn_bit_flips": skipped,
                "recorder_saw_all_live": fz.recorder_rejected >= counted,
                "flood_s": flood_s,
                "flood_ticks": flood_ticks,
                "rss_kb": rss,
            },
            indent=1,
        )
    )


# -- the test --------------------------------------------------------------------------------------
def test_a_flood_of_hostile_payloads_changes_nothing_is_counted_and_costs_no_memory(
    tmp_path: Path, router: str
) -> None:
    scenario = fuzz_scenario(tmp_path)
    out, report, run_id = tmp_path / "run", tmp_path / "fuzz.json", "fuzzed"
    fuzzer = subprocess.Popen(
        [sys.executable, "-m", "tests.test_bus_fuzz", router, run_id, str(scenario), str(out), str(report)],
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    launch: subprocess.Popen[str] | None = None
    try:
        assert fuzzer.stdout is not None
        assert fuzzer.stdout.readline() == "subscribed\n", fuzzer.communicate()
        launch = subprocess.Popen(
            launch_command(scenario, out, "--connect", router, "--run-id", run_id),
            env=child_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _, fuzz_err = fuzzer.communicate(timeout=120)
        assert fuzzer.returncode == 0, fuzz_err
        _, err = launch.communicate(timeout=120)
    finally:
        for proc in (fuzzer, launch):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    got = json.loads(report.read_text())
    print(json.dumps({k: got[k] for k in ("counted", "uncertain", "flood_s", "flood_ticks", "rss_kb")}))

    # no process crashed: the launcher exits 0 only if every child did, and each said goodbye
    assert launch.returncode == 0, err
    last_lines = {f.stem: f.read_text().strip().splitlines()[-1] for f in (out / "logs").iterdir()}
    assert re.match(r"clock: lockstep run ended after tick \d+ \(all_left\)", last_lines.pop("clock"))
    assert re.match(r"recorder: \d+ records, 0 sequence gaps", last_lines.pop("recorder"))
    assert sorted(last_lines) == [f"uav-{u}" for u in ("a1", "b2")]
    assert all(re.match(r"uav \S+: arrived at tick", line) for line in last_lines.values()), last_lines
    assert got["recorder_saw_all_live"], got
    assert sum(got["kinds"].values()) >= 10_000

    # the trajectory is `zenswarm simulate`'s, bit for bit
    sim = tmp_path / "simulate"
    subprocess.run(
        [sys.executable, "-m", "zenswarm.cli", "simulate", str(scenario), "--out", str(sim), "--no-plots"],
        env=child_env(),
        check=True,
        capture_output=True,
    )
    want, have = read_trajectory(sim / "trajectory.npz"), read_trajectory(out / "trajectory.npz")
    assert np.array_equal(have.t, want.t)
    assert np.array_equal(have.position, want.position, equal_nan=True)
    assert np.array_equal(have.velocity, want.velocity, equal_nan=True)
    assert have.arrival_time == want.arrival_time

    # the recorder's counts: per reason at least the payloads of that reason, in total exactly all
    rejected = json.loads((out / "metrics.json").read_text())["rejected"]
    exact = {r: n for r, n in got["exact"].items() if r != "(not received)"}
    for reason, n in exact.items():
        assert n <= rejected.get(reason, 0) <= n + got["uncertain"], (reason, rejected, got)
    assert sum(rejected.values()) == got["counted"], (rejected, got)

    # memory: no UAV kept what the flood sent
    before, _, _, huge, last = got["rss_kb"]
    for uav in before:
        assert last[uav] - huge[uav] < MAX_REPEAT_KB, (uav, got["rss_kb"])
        assert last[uav] - before[uav] < MAX_GROWTH_KB, (uav, got["rss_kb"])


if __name__ == "__main__":
    endpoint_, run_id_, scenario_, out_, report_ = sys.argv[1:]
    asyncio.run(fuzz(endpoint_, run_id_, Path(scenario_), Path(out_), Path(report_)))
