"""Faults of a distributed run, for real (router, clock, recorder and UAV processes):

* a kill -9 of the launcher leaves no process of the run alive (the router included);
* SIGTERM or SIGINT while the launcher is still starting its children stops those started and
  exits 143 or 130;
* a router stopped (SIGSTOP) beyond zenoh's lease is named as the router;
* a clock that dies, or a router, makes standalone UAVs exit with a one-line error naming it after a
  timeout;
* a UAV stopped for a few seconds: a lockstep run waits and still equals the engine bit for bit;
* a lockstep clock keeps within its lag of the recorder's reports, and names a recorder that
  stopped reporting;
  a realtime run goes on and the UAV's coasted and lagging ticks show in metrics.json.

(kill -9 of the router, clock, recorder and a UAV in a launch: tests/test_distributed.py.)
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from tests.helpers import with_t_max
from tests.test_distributed import (
    assert_nothing_left,
    launch_cmd,
    launching,
    pids_of,
    recorded_ticks,
    wait_for,
)
from zenswarm import keys
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.bus import Bus
from zenswarm.engine import simulate
from zenswarm.messages import SCHEMA_VERSION, Inbox, Metrics, Start, Tick, UavState, encode
from zenswarm.scenario import load_scenario
from zenswarm.sim_clock import service as clock_service
from zenswarm.sim_clock.service import ClockConfig, ClockError, ClockService

pytestmark = pytest.mark.zenoh


def lanes_toml(n: int, t_max: float) -> str:
    """`n` fixed-wing UAVs in swarms of 10 on lanes 3 km apart, flying +x (no inter-swarm contact)."""
    lines = ['name = "lanes"', "dt = 0.1", f"t_max = {t_max}", ""]
    for s in range((n + 9) // 10):
        lines += [
            "[[swarm]]",
            f'label = "S{s}"',
            'uav_type = "fixed_wing"',
            f"target = [20000.0, {3000.0 * s}, 0.0]",
        ]
        for m in range(min(10, n - 10 * s)):
            pos = f"[{30.0 * (m % 5)}, {3000.0 * s + 30.0 * (m // 5)}, 0.0]"
            lines += [
                "[[swarm.uav]]",
                f'id = "u{10 * s + m + 1}"',
                f"position = {pos}",
                "velocity = [5.0, 0.0, 0.0]",
            ]
    return "\n".join(lines) + "\n"


def gone(pids: dict[str, int]) -> bool:
    try:
        assert_nothing_left(pids)
    except AssertionError:
        return False
    return True


@pytest.mark.slow
def test_kill_9_of_the_launcher_leaves_no_process_of_the_run(tmp_path: Path) -> None:
    with launching("paper-4", tmp_path) as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 30, 60, "30 recorded ticks")
        pids = pids_of(tmp_path)
        assert {"router", "recorder", "clock"} <= set(pids)
        os.kill(pids["launcher"], signal.SIGKILL)
        proc.communicate(timeout=10)
        wait_for(lambda: gone(pids), 5, "every process of the run to exit")
    assert recorded_ticks(tmp_path) >= 30  # the recording the recorder flushed reads back
    report = subprocess.run(
        [sys.executable, "-m", "zenswarm.cli", "report", str(tmp_path), "--no-plots"],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert report.returncode == 0, report.stderr
    assert read_trajectory(tmp_path / "trajectory.npz").steps >= 30


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_while_spawning_stops_the_children_started_so_far(
    tmp_path: Path, sig: signal.Signals
) -> None:
    n = 100
    scenario = tmp_path / "lanes.toml"
    scenario.write_text(lanes_toml(n, 10.0))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        launch_cmd(scenario, out), env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:

        def uavs_started() -> int:
            try:
                return sum(name.startswith("uav-") for name in pids_of(out))
            except (OSError, ValueError):
                return 0

        deadline = time.monotonic() + 60
        while uavs_started() < 1 and time.monotonic() < deadline:
            time.sleep(0.002)  # polling pids.json: the spawn loop moves fast
        proc.send_signal(sig)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + sig, err
    assert f"interrupted ({sig.name}) while starting" in err, err
    pids = pids_of(out)
    spawned = sum(name.startswith("uav-") for name in pids)
    assert 0 < spawned < n  # it stopped spawning
    assert_nothing_left(pids)


@pytest.mark.slow
def test_a_stopped_router_is_named_as_the_router(tmp_path: Path) -> None:
    """SIGSTOP of the router: after zenoh's lease (10 s) every client loses it and the clock loses
    every UAV; the launcher names the router, not the clock."""
    with launching("paper-4", tmp_path, "--mode", "realtime") as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 20, 60, "20 recorded ticks")
        pid = pids_of(tmp_path)["router"]
        os.kill(pid, signal.SIGSTOP)
        _out, err = proc.communicate(timeout=90)
    assert proc.returncode == 1, err
    assert re.search(rf"error: router \(pid {pid}\) is stopped \(SIGSTOP\) at tick \d+", err), err
    assert_nothing_left(pids_of(tmp_path))
    assert read_trajectory(tmp_path / "trajectory.npz").steps >= 20


def test_standalone_uavs_exit_with_one_line_when_the_clock_dies(router: str, tmp_path: Path) -> None:
    scenario = ROOT / "scenarios" / "t1.toml"
    common = ["--scenario", str(scenario), "--run-id", "clockless", "--connect", router]

    def start(module: str, *args: str, stderr: int = subprocess.PIPE) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-m", module, *common, *args],
            env=child_env(),
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            text=True,
        )

    uavs = [start("zenswarm.agents", "--uav-id", u) for u in load_scenario(scenario).ids]
    clock = start("zenswarm.sim_clock", "--mode", "realtime", "--rate", "1", stderr=subprocess.DEVNULL)
    try:
        time.sleep(8.0)  # joined and flying (t1 lasts 120 s at rate 1)
        assert clock.poll() is None and all(u.poll() is None for u in uavs)
        clock.kill()
        killed_at = time.monotonic()
        errs = [u.communicate(timeout=30)[1] for u in uavs]
        waited = time.monotonic() - killed_at
    finally:
        for p in [*uavs, clock]:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert [u.returncode for u in uavs] == [1, 1], errs
    for err in errs:
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert re.fullmatch(
            r"uav \w+: error: the clock is gone \(its liveliness token vanished 5 s ago,"
            r" at tick \d+\); stopping",
            lines[0],
        ), err
    assert 5.0 <= waited < 15.0


def test_a_standalone_uav_that_loses_its_router_says_so_not_that_the_clock_is_gone(tmp_path: Path) -> None:
    from tests.conftest import free_endpoint, wait_accepting

    endpoint = free_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.router", "--listen", endpoint, "--insecure"],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    scenario = ROOT / "scenarios" / "t1.toml"
    common = ["--scenario", str(scenario), "--run-id", "routerless", "--connect", endpoint]
    procs: list[subprocess.Popen[str]] = []
    try:
        wait_accepting(endpoint, router)
        procs = [
            subprocess.Popen(
                [sys.executable, "-m", module, *common, *args],
                env=child_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE if module == "zenswarm.agents" else subprocess.DEVNULL,
                text=True,
            )
            for module, args in [
                ("zenswarm.sim_clock", ["--mode", "realtime", "--rate", "1"]),
                *[("zenswarm.agents", ["--uav-id", u]) for u in load_scenario(scenario).ids],
            ]
        ]
        time.sleep(8.0)  # joined and flying
        assert all(p.poll() is None for p in procs)
        router.kill()
        router.wait()
        errs = [p.communicate(timeout=30)[1] for p in procs[1:]]
    finally:
        for p in [*procs, router]:
            if p.poll() is None:
                p.kill()
                p.wait()
    for p, err in zip(procs[1:], errs, strict=True):
        assert p.returncode == 1, err
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert re.fullmatch(
            rf"uav \w+: error: lost the router at {re.escape(endpoint)} for 5 s at tick \d+; stopping",
            lines[0],
        ), err


def test_a_uav_stopped_for_seconds_in_lockstep_delays_the_run_which_still_equals_the_engine(
    tmp_path: Path,
) -> None:
    """Shorter than zenoh's lease (10 s), a stop only delays every tick: the clock waits."""
    with launching("paper-1", tmp_path) as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 50, 60, "50 recorded ticks")
        pid = pids_of(tmp_path)["uav-uav2"]
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(4.0)
            frozen = recorded_ticks(tmp_path)
            time.sleep(1.0)
            assert recorded_ticks(tmp_path) <= frozen + 1  # the run waits for uav2
        finally:
            os.kill(pid, signal.SIGCONT)
        _out, err = proc.communicate(timeout=150)
    assert proc.returncode == 0, err
    assert_nothing_left(pids_of(tmp_path))
    engine = simulate(load_scenario(ROOT / "scenarios" / "paper-1.toml"))
    got = read_trajectory(tmp_path / "trajectory.npz")
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    assert np.array_equal(got.velocity, engine.velocity, equal_nan=True)


async def answer_every_tick(bus: Bus, run: str, ticks: list[int]) -> None:
    """A one-UAV run's UAV `u1`: its state for the Start and for every tick (noted in `ticks`)."""
    inbox = Inbox(run)
    sub = bus.subscribe(f"{keys.run_root(run)}/**", wake_on=keys.wake_prefixes(run))
    bus.declare_token(keys.alive(run, "uav", "u1"))
    while True:
        for sample in await sub.batch(None):
            msg = inbox.accept(sample.key, sample.payload)
            if isinstance(msg, Start | Tick):
                ticks.append(msg.tick)
                state = UavState(
                    **{"v": SCHEMA_VERSION, "run_id": run, "sender": "u1", "seq": msg.tick},
                    tick=msg.tick,
                    t=msg.tick * 0.1,
                    swarm="A",
                    uav_type="fixed_wing",
                    pos=(2.0 * msg.tick, 0.0, 0.0),
                    vel=(20.0, 0.0, 0.0),
                    goal=(1e4, 0.0, 0.0),
                )
                bus.publish(keys.state(run, "A", "u1"), encode(state))


def report_recorded(bus: Bus, run: str, tick: int) -> None:
    """The recorder's `Metrics`: tick `tick` is complete."""
    head = {"v": SCHEMA_VERSION, "run_id": run, "sender": "recorder", "seq": tick + 1, "tick": tick}
    msg = Metrics(
        **head, t=0.1 * tick, n_live=1, min_inter_swarm_m=None, min_intra_swarm_m=None, gaps=0, rejected=0
    )
    bus.publish(keys.metrics(run), encode(msg))


async def until_quiet(ticks: list[int]) -> int:
    """The last tick once none came for 1 s (a condition, polled)."""
    seen = -1
    while seen != len(ticks):
        seen = len(ticks)
        await asyncio.sleep(1.0)
    return ticks[-1]


def test_a_lockstep_clock_keeps_within_its_lag_of_the_recorder_and_names_a_stalled_one(
    router: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real router and clock; a UAV that answers every tick and a recorder that reports only when
    told (sessions of this test). The clock issues no tick more than `recorder_lag` ahead of the
    recorder's last report; a recorder whose token vanishes holds nothing; one that never reports
    stops the run, named. (Unheld, a CPU-starved recorder fell behind without bound: at 1000 UAVs
    the router closed its link, and what it had not yet received was lost.)"""
    monkeypatch.setattr(clock_service, "STALL_TIMEOUT_S", 2.0)
    lag = 6

    def config(run: str) -> ClockConfig:
        return ClockConfig(run, router, ["u1"], 0.1, 3.0, wait_for=["recorder/recorder"], recorder_lag=lag)

    async def held_then_released() -> None:
        ticks: list[int] = []
        async with Bus(router) as uav, Bus(router) as recorder:
            token = recorder.declare_token(keys.alive("lag-1", "recorder", "recorder"))
            flying = asyncio.create_task(answer_every_tick(uav, "lag-1", ticks))
            clock = asyncio.create_task(ClockService(config("lag-1")).run())
            try:
                assert await until_quiet(ticks) == lag  # nothing recorded yet: ticks 1 .. lag
                report_recorded(recorder, "lag-1", 4)
                assert await until_quiet(ticks) == 4 + 1 + lag  # lag ticks past the first unrecorded one
                token.close()  # the recorder is gone: nothing holds the run, which flies to t_max
                done = await asyncio.wait_for(clock, 30.0)
                assert done.finish.reason == "t_max" and ticks[-1] == 30, ticks
            finally:
                flying.cancel()
                clock.cancel()

    async def never_reported() -> None:
        async with Bus(router) as uav, Bus(router) as recorder:
            recorder.declare_token(keys.alive("lag-2", "recorder", "recorder"))
            flying = asyncio.create_task(answer_every_tick(uav, "lag-2", []))
            try:
                await asyncio.wait_for(ClockService(config("lag-2")).run(), 30.0)
            finally:
                flying.cancel()

    asyncio.run(held_then_released())
    why = f"stalled at tick {lag}: the recorder has reported tick -1 complete, no later one, for 2 s"
    with pytest.raises(ClockError, match=why):
        asyncio.run(never_reported())


@pytest.mark.slow
def test_a_uav_stopped_beyond_the_lease_in_lockstep_is_named(tmp_path: Path) -> None:
    with launching("paper-1", tmp_path) as proc:
        wait_for(lambda: recorded_ticks(tmp_path) >= 50, 60, "50 recorded ticks")
        pid = pids_of(tmp_path)["uav-uav2"]
        os.kill(pid, signal.SIGSTOP)
        _out, err = proc.communicate(timeout=90)
    assert proc.returncode == 1, err
    assert re.search(rf"error: UAV uav2 \(pid {pid}\) is stopped \(SIGSTOP\) at tick \d+", err), err
    assert_nothing_left(pids_of(tmp_path))


def test_a_uav_stopped_in_realtime_shows_as_coasted_and_lagging_and_the_run_goes_on(tmp_path: Path) -> None:
    scenario = with_t_max(ROOT / "scenarios" / "paper-4.toml", 30.0, tmp_path)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        launch_cmd(scenario, out, "--mode", "realtime", "--rate", "2"),
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(lambda: recorded_ticks(out) >= 30, 60, "30 recorded ticks")
        pid = pids_of(out)["uav-uav4"]
        os.kill(pid, signal.SIGSTOP)
        time.sleep(3.0)  # 60 ticks at rate 2
        os.kill(pid, signal.SIGCONT)
        _out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert_nothing_left(pids_of(out))
    rt = json.loads((out / "metrics.json").read_text())["realtime"]
    assert rt["ticks"] == 300  # the run went on to t_max
    me = rt["per_uav"]["uav4"]
    assert me["coasted_ticks"] >= 30 and me["lagging_ticks"] >= 30, rt["per_uav"]
    others = [v["coasted_ticks"] for u, v in rt["per_uav"].items() if u != "uav4"]
    assert max(others) < me["coasted_ticks"], rt["per_uav"]
    assert rt["stale_decisions"] > 0  # the peers dead-reckoned uav4 meanwhile
