"""The distributed runtime for real: a zenoh router, a clock, a recorder and one OS process per UAV.

* lockstep launches of the paper scenarios equal the in-process engine (bit for bit);
* nothing is left running after success, Ctrl-C (SIGINT to the launcher) or a kill -9 of a UAV,
  the recorder, the router or the clock; the part is named and the recorded data survives
  (more faults: tests/test_faults.py);
* realtime at 10× keeps every inter-swarm pair at ≥ d0; a realtime run far beyond what the host
  sustains is flagged overloaded (and `--strict` exits 3), a modest one is not, and in both the
  live minimum the launcher prints is the final one of metrics.json;
* the bus itself: pub/sub through the router, liveliness, forged messages dropped.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from tests.helpers import with_t_max
from zenswarm import keys
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.analysis.recorder import read_log
from zenswarm.bus import Bus, BusError
from zenswarm.engine import simulate
from zenswarm.lifecycle import run_service
from zenswarm.messages import SCHEMA_VERSION, Inbox, UavState, encode
from zenswarm.scenario import load_scenario

pytestmark = pytest.mark.zenoh


def launch_cmd(scenario: str | Path, out: Path, *extra: str) -> list[str]:
    """`zenswarm launch` of a shipped scenario (by name) or of a scenario file (a Path)."""
    path = scenario if isinstance(scenario, Path) else ROOT / "scenarios" / f"{scenario}.toml"
    return [
        sys.executable,
        "-m",
        "zenswarm.cli",
        "launch",
        str(path),
        "--out",
        str(out),
        "--no-plots",
        *extra,
    ]


def run_launch(
    scenario: str | Path, out: Path, *extra: str, timeout: float = 150
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        launch_cmd(scenario, out, *extra), env=child_env(), capture_output=True, text=True, timeout=timeout
    )


def pids_of(out: Path) -> dict[str, int]:
    pids: dict[str, int] = json.loads((out / "pids.json").read_text())
    return pids


def assert_nothing_left(pids: dict[str, int]) -> None:
    """No process the launcher started is still alive (checked in /proc; zombies count as alive)."""
    alive = []
    for name, pid in pids.items():
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if b"python" in cmdline:  # the pid was not reused by something unrelated
            alive.append(f"{name} ({pid})")
    assert not alive, f"left running: {alive}"


def wait_for(condition: object, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():  # type: ignore[operator]
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)  # polling a file-system condition


@contextlib.contextmanager
def launching(scenario: str, out: Path, *extra: str) -> Iterator[subprocess.Popen[str]]:
    """A launch running in the background (stdout/stderr piped); killed if still running at exit."""
    proc = subprocess.Popen(
        launch_cmd(scenario, out, *extra),
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def recorded_ticks(out: Path) -> int:
    try:
        log = read_log(out / "states.log")
    except (OSError, ValueError):
        return -1
    return max((m.tick for m in log.messages if isinstance(m, UavState)), default=-1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-1", "paper-2", "paper-3", "paper-4"])
def test_lockstep_launch_equals_the_engine(name: str, tmp_path: Path) -> None:
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    result = run_launch(name, tmp_path)
    assert result.returncode == 0, result.stderr
    pids = pids_of(tmp_path)
    uav_pids = {pids[f"uav-{u}"] for u in scenario.ids}
    assert len(uav_pids) == len(scenario.ids)  # N distinct UAV processes
    assert os.getpid() not in uav_pids
    assert_nothing_left(pids)

    got = read_trajectory(tmp_path / "trajectory.npz")
    engine = simulate(scenario)
    expected = engine.position
    assert got.ids == engine.ids
    assert got.position.shape == expected.shape
    assert np.nanmax(np.abs(got.position - expected)) <= 1e-9
    assert np.array_equal(got.position, expected, equal_nan=True)  # in fact bit-equal
    assert got.arrival_time == engine.arrival_time
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["violations"] == 0
    # the recorder's last live metrics on the bus (seen by the launcher) agree with metrics.json
    live = re.search(r"live min inter-swarm (\d+\.\d+) m", result.stdout)
    assert live, result.stdout
    assert float(live.group(1)) == round(metrics["min_inter_swarm_distance_m"], 3)
    print(result.stdout.strip().splitlines()[-2])  # ticks/s, visible with -s


def test_a_lockstep_launch_off_the_step_grid_flies_the_engines_steps(tmp_path: Path) -> None:
    """t_max = 0.25 s, dt = 0.1 s: the clock stopped after round(2.5) = 2 ticks, the engine after 3."""
    path = with_t_max(ROOT / "scenarios" / "t1.toml", 0.25, tmp_path)
    out = tmp_path / "run"
    result = run_launch(path, out)
    assert result.returncode == 0, result.stderr
    assert_nothing_left(pids_of(out))
    got = read_trajectory(out / "trajectory.npz")
    assert got.steps == 3  # the first k with k·dt ≥ t_max
    engine = simulate(load_scenario(path))
    assert got.steps == engine.steps
    assert np.array_equal(got.t, engine.t)
    assert np.array_equal(got.position, engine.position, equal_nan=True)


@pytest.mark.slow
def test_cpu_binding_round_robin_binds_every_thread_of_every_child(tmp_path: Path) -> None:
    cpus = sorted(os.sched_getaffinity(0))
    with launching("paper-1", tmp_path, "--cpu-binding", "round-robin") as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 5, 60, "5 recorded ticks")
        children = [pid for name, pid in pids_of(tmp_path).items() if name != "launcher"]  # start order
        bound = {}
        for n, pid in enumerate(children):
            threads = os.listdir(f"/proc/{pid}/task")
            assert len(threads) > 1  # zenoh's threads are running
            bound[pid] = ({cpus[n % len(cpus)]}, [os.sched_getaffinity(int(t)) for t in threads])
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "bound to CPUs" in out
    for pid, (want, got) in bound.items():
        assert all(mask == want for mask in got), (pid, want, got)


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="Linux's SCHED_BATCH")
@pytest.mark.parametrize(
    ("mode", "policy", "named"),
    [(["lockstep"], "SCHED_BATCH", "batch"), (["realtime", "--rate", "20"], "SCHED_OTHER", "normal")],
)
def test_every_thread_of_every_child_runs_under_the_modes_scheduler(
    tmp_path: Path, mode: list[str], policy: str, named: str
) -> None:
    """`--scheduler auto`: a lockstep launch (a throughput job) starts its processes under
    SCHED_BATCH, inherited by every thread; a realtime one leaves them under the normal policy."""
    with launching("paper-1", tmp_path, "--mode", *mode) as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 5, 60, "5 recorded ticks")
        children = [pid for name, pid in pids_of(tmp_path).items() if name != "launcher"]
        threads = [int(t) for pid in children for t in os.listdir(f"/proc/{pid}/task")]
        policies = {os.sched_getscheduler(t) for t in threads}
        proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert policies == {getattr(os, policy)}
    assert json.loads((tmp_path / "manifest.json").read_text())["scheduler"] == named


@pytest.mark.slow
def test_sigint_stops_every_process_and_keeps_the_recording(tmp_path: Path) -> None:
    with launching("paper-4", tmp_path) as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 20, 60, "20 recorded ticks")
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "interrupted" in err
    assert_nothing_left(pids_of(tmp_path))
    traj = read_trajectory(tmp_path / "trajectory.npz")
    assert traj.steps >= 20


@pytest.mark.slow
@pytest.mark.parametrize(
    ("victim", "named"),
    [
        ("uav-uav4", r"UAV uav4 \(pid {pid}\) died with signal KILL \(9\) at tick \d+"),
        ("recorder", r"recorder \(pid {pid}\) died with signal KILL \(9\)"),
        ("router", r"error: router \(pid {pid}\) died with signal KILL \(9\) at tick \d+"),
        ("clock", r"error: clock \(pid {pid}\) died with signal KILL \(9\) at tick \d+"),
    ],
    ids=["uav", "recorder", "router", "clock"],
)
def test_a_killed_part_is_named_everything_stops_and_the_recording_survives(
    tmp_path: Path, victim: str, named: str
) -> None:
    with launching("paper-4", tmp_path) as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 30, 60, "30 recorded ticks")
        pid = pids_of(tmp_path)[victim]
        os.kill(pid, signal.SIGKILL)
        _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert re.search(named.format(pid=pid), err), err
    assert "recorded data kept in" in err
    assert_nothing_left(pids_of(tmp_path))
    assert recorded_ticks(tmp_path) >= 30  # what was flushed before the kill reads back intact
    traj = read_trajectory(tmp_path / "trajectory.npz")
    assert traj.steps >= 30


@pytest.mark.slow
def test_realtime_at_rate_10_keeps_the_swarms_apart(tmp_path: Path) -> None:
    result = run_launch("paper-4", tmp_path, "--mode", "realtime", "--rate", "10")
    assert result.returncode == 0, result.stderr
    assert_nothing_left(pids_of(tmp_path))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    lag = (tmp_path / "logs" / "clock.log").read_text().strip()  # missed ticks: how loaded the host was
    assert metrics["all_arrived"], lag
    assert metrics["min_inter_swarm_distance_m"] >= 15.0, (lag, metrics)
    print(lag)


def live_min(stdout: str) -> float:
    """The live minimum inter-swarm distance of the launcher's last line about the run [m]."""
    m = re.search(r"live min inter-swarm ([0-9.]+) m", stdout)
    assert m is not None, stdout
    return float(m.group(1))


def assert_realtime_figures_are_sane(metrics: dict[str, object], stdout: str) -> dict[str, object]:
    rt = metrics["realtime"]
    assert isinstance(rt, dict)
    assert rt["uavs_reporting"] == metrics["n_uavs"]  # every UAV's final stats arrived
    assert 0 <= rt["missed_ticks"] <= rt["ticks"]
    assert metrics["max_path_overhead"] is not None and metrics["max_path_overhead"] >= 0.0
    final = metrics["min_inter_swarm_distance_m"]
    assert isinstance(final, float)
    assert live_min(stdout) == pytest.approx(final, abs=5e-4)  # printed with 3 decimals
    return rt


def test_an_overloaded_realtime_run_is_flagged_and_strict_exits_3(tmp_path: Path) -> None:
    scenario = with_t_max(ROOT / "scenarios" / "paper-4.toml", 60.0, tmp_path)
    out = tmp_path / "out"
    result = run_launch(scenario, out, "--mode", "realtime", "--rate", "1000", "--strict")
    assert result.returncode == 3, result.stderr
    assert "warning: realtime run overloaded" in result.stderr
    assert_nothing_left(pids_of(out))
    metrics = json.loads((out / "metrics.json").read_text())
    rt = assert_realtime_figures_are_sane(metrics, result.stdout)
    assert rt["overloaded"] is True and rt["overload_reasons"], rt
    assert rt["requested_rate"] == pytest.approx(1000.0)
    # 1000 × is beyond any 2-core host: decisions go stale, UAVs coast, or the clock falls behind
    assert rt["stale_decision_share"] > 0.05 or rt["coasted_share"] > 0.05 or rt["achieved_rate"] < 900


def test_a_modest_realtime_run_keeps_up_and_its_live_minimum_is_the_final_one(tmp_path: Path) -> None:
    scenario = with_t_max(ROOT / "scenarios" / "paper-1.toml", 15.0, tmp_path)
    out = tmp_path / "out"
    result = run_launch(scenario, out, "--mode", "realtime", "--rate", "3", "--strict")
    metrics = json.loads((out / "metrics.json").read_text())
    assert result.returncode == 0, (result.stderr, metrics.get("realtime"))
    assert "overloaded" not in result.stderr
    rt = assert_realtime_figures_are_sane(metrics, result.stdout)
    assert rt["overloaded"] is False, rt
    assert rt["achieved_rate"] == pytest.approx(3.0, rel=0.1)
    assert rt["stale_decision_share"] <= 0.05 and rt["coasted_share"] <= 0.05


def test_bus_pub_sub_liveliness_and_forgery_through_the_router(router: str) -> None:
    run = "bus-test"

    async def scenario() -> None:
        async with Bus(router) as a, Bus(router) as b:
            sub = b.subscribe(keys.all_states(run))
            members = b.watch_liveliness(keys.all_alive(run))
            token = a.declare_token(keys.alive(run, "uav", "uav3"))
            assert await members.next(5) == (keys.alive(run, "uav", "uav3"), True)
            genuine = UavState(
                v=SCHEMA_VERSION,
                run_id=run,
                sender="uav3",
                seq=0,
                tick=0,
                t=0.0,
                swarm="A",
                uav_type="quadrotor",
                pos=(1.0, 2.0, 3.0),
                vel=(0.0, 1.0, 0.0),
                goal=(0.0, 0.0, 0.0),
            )
            forged = UavState(
                **{**{f: getattr(genuine, f) for f in genuine.__struct_fields__}, "sender": "uav4"}
            )
            # a subscription is live at the router once the first message arrives: retry until then
            inbox = Inbox(run)
            async with asyncio.timeout(10):
                got = None
                while got is None:
                    a.publish(keys.state(run, "A", "uav3"), encode(forged))
                    a.publish(keys.state(run, "A", "uav3"), b"\x00junk")
                    a.publish(keys.state(run, "A", "uav3"), encode(genuine))
                    for _ in range(3):
                        sample = await sub.next(1.0)
                        msg = inbox.accept(sample.key, sample.payload)
                        got = got or msg
            assert got == genuine
            assert inbox.rejected["sender_mismatch"] >= 1
            assert inbox.rejected["malformed"] >= 1
            token.close()
            assert await members.next(5) == (keys.alive(run, "uav", "uav3"), False)

    asyncio.run(scenario())


def test_a_lazy_subscription_wakes_only_for_urgent_keys_and_keeps_the_order(router: str) -> None:
    """States queue without waking the consumer; the tick that follows them wakes it, and the
    batch holds everything in arrival order. Made eager, any state wakes it."""
    run = "lazy-test"

    async def scenario() -> None:
        async with Bus(router) as a, Bus(router) as b:
            sub = b.subscribe(f"{keys.run_root(run)}/**", wake_on=keys.wake_prefixes(run))
            state_key, tick_key = keys.state(run, "A", "uav1"), keys.tick(run)
            async with asyncio.timeout(10):  # the subscription is live once a sample gets through
                while not sub.pending():
                    a.publish(state_key, b"warm-up")
                    await asyncio.sleep(0.05)
                # warm-ups may still be on their way: a tick published behind them (the router
                # keeps one publisher session's order) wakes a batch once they have all arrived
                a.publish(tick_key, b"fence")
                while b"fence" not in [s.payload for s in await sub.batch(5.0)]:
                    pass
            for n in range(5):
                a.publish(state_key, b"s%d" % n)
            with pytest.raises(TimeoutError):  # states alone do not wake a lazy subscription
                await sub.batch(0.5)
            a.publish(tick_key, b"tick")
            batch = await sub.batch(5.0)
            assert [s.payload for s in batch] == [b"s0", b"s1", b"s2", b"s3", b"s4", b"tick"]
            sub.eager = True
            a.publish(state_key, b"late")
            assert [s.payload for s in await sub.batch(5.0)] == [b"late"]

    asyncio.run(scenario())


def test_a_closed_lazy_subscription_raises_no_zenoh_error(router: str) -> None:
    """Its FIFO channel is undeclared with it: reading it then raised zenoh.ZError ("Undeclared
    subscriber") past the seam, where the services expected the end of the subscription."""

    async def scenario() -> None:
        async with Bus(router) as a:
            lazy = a.subscribe(
                f"{keys.run_root('lazy-closed')}/**", wake_on=keys.wake_prefixes("lazy-closed")
            )
            lazy.close()
            assert lazy.pending() == []

    asyncio.run(scenario())


def test_waiting_on_a_closed_subscription_raises_bus_error(router: str) -> None:
    """Closed by us or by zenoh (its drop callback, when the session goes), a subscription raises
    the bus's own BusError to whoever waits on it, eager, lazy or liveliness alike."""
    run = "closed-test"
    closed = "the subscription closed (session lost)"

    async def scenario() -> None:
        async with Bus(router) as a:
            eager = a.subscribe(keys.all_states(run))
            lazy = a.subscribe(f"{keys.run_root(run)}/**", wake_on=keys.wake_prefixes(run))
            members = a.watch_liveliness(keys.all_alive(run))
            for sub in (eager, lazy, members):
                sub.close()
            for sub in (eager, lazy, members):
                with pytest.raises(BusError, match=re.escape(closed)):
                    await sub.next(1.0)
                with pytest.raises(BusError, match=re.escape(closed)):
                    await sub.batch(1.0)
            with pytest.raises(BusError, match=re.escape(closed)):
                async for _ in eager:
                    pass

        async with Bus(router) as b:  # the session closes under consumers that are waiting
            eager = b.subscribe(keys.all_states(run))
            lazy = b.subscribe(f"{keys.run_root(run)}/**", wake_on=keys.wake_prefixes(run))
            members = b.watch_liveliness(keys.all_alive(run))
            waiting = [
                asyncio.create_task(eager.next(10.0)),
                asyncio.create_task(lazy.batch(10.0)),
                asyncio.create_task(members.next(10.0)),
            ]
            await asyncio.sleep(0)  # let each one start waiting
            b.session.close()  # (not Bus.close: zenoh's drop callbacks must end the waits)
            done = await asyncio.gather(*waiting, return_exceptions=True)
            assert [type(d) for d in done] == [BusError] * 3, done

    asyncio.run(scenario())


def test_a_service_whose_session_closes_says_so_in_one_line(
    router: str, capsys: pytest.CaptureFixture[str]
) -> None:
    async def body() -> int:
        async with Bus(router) as bus:
            sub = bus.subscribe(f"{keys.run_root('lost')}/**", wake_on=keys.wake_prefixes("lost"))
            bus.session.close()
            await sub.batch(5.0)
        return 0

    assert asyncio.run(run_service("recorder", body)) == 1
    assert capsys.readouterr().err == "recorder: error: the subscription closed (session lost)\n"


def test_a_forger_on_the_bus_changes_nothing_and_its_messages_are_counted(tmp_path: Path) -> None:
    """During a lockstep launch a plain bus client publishes NaN states of a phantom, states of past
    and far-future ticks, a copy of a real UAV's state elsewhere, a Stop on a UAV's control key and
    forged ticks: nothing crashes, the run equals the engine bit for bit, metrics.json counts them.
    The launch is --insecure, so that the forgeries reach the decoder: with auth on, the router's
    ACL drops them first (tests/test_auth.py)."""
    from zenswarm.messages import Stop, Tick

    scenario = load_scenario(ROOT / "scenarios" / "t1.toml")
    out = tmp_path / "run"
    with launching("t1", out, "--insecure") as proc:
        assert proc.stdout is not None
        run_id = re.search(r"run id (\S+),", proc.stdout.readline())[1]  # type: ignore[index]
        endpoint = re.search(r"router (\S+);", proc.stdout.readline())[1]  # type: ignore[index]

        async def forge() -> int:
            sent = 0
            async with Bus(endpoint) as bus:
                sub = bus.subscribe(keys.all_states(run_id), remote_only=True)
                while True:
                    sample = await sub.next(60)
                    s = msgspec.msgpack.decode(sample.payload, type=UavState)
                    if s.tick >= 5:
                        break
                head = {"v": SCHEMA_VERSION, "run_id": run_id, "seq": 0}
                forged = [
                    (
                        keys.state(run_id, "Z", "ghost"),
                        msgspec.structs.replace(s, sender="ghost", swarm="Z", pos=(math.nan,) * 3),
                    ),
                    (sample.key, msgspec.structs.replace(s, tick=s.tick - 2, pos=(0.0, 0.0, 0.0))),
                    (sample.key, msgspec.structs.replace(s, tick=10**9)),
                    (sample.key, msgspec.structs.replace(s, tick=-1)),
                    (sample.key, msgspec.structs.replace(s, pos=(s.pos[0] + 2.0, s.pos[1], s.pos[2]))),
                    (
                        keys.control(run_id, "uav", s.sender),
                        Stop(**head, sender=s.sender, tick=s.tick, t=s.t, reason="t_max"),
                    ),  # type: ignore[arg-type]
                    (
                        keys.tick(run_id),
                        Tick(**head, sender="clock", tick=s.tick, t=s.t, mode="lockstep", n_states=1),
                    ),  # type: ignore[arg-type]
                    (
                        keys.tick(run_id),
                        Tick(**head, sender="clock", tick=10**6, t=1e5, mode="lockstep", n_states=1),
                    ),  # type: ignore[arg-type]
                ]
                for key, msg in forged:
                    bus.publish(key, encode(msg))
                    sent += 1
                await asyncio.sleep(0.5)
            return sent

        assert asyncio.run(forge()) == 8
        _, err = proc.communicate(timeout=150)
        assert proc.returncode == 0, err
    assert "Traceback" not in err
    engine = simulate(scenario)
    got = read_trajectory(out / "trajectory.npz")
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    assert np.array_equal(got.velocity, engine.velocity, equal_nan=True)
    rejected = json.loads((out / "metrics.json").read_text())["rejected"]
    assert sum(rejected.values()) >= 7, rejected
    for reason in ("nonfinite", "tick_future", "tick_past", "duplicate", "wrong_type", "tick_window"):
        assert rejected.get(reason, 0) >= 1, rejected
