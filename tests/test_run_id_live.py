"""A run id already live on a router is refused: a second launch of it (`--connect` to the first's
router) refuses to start any process, and so do a second clock, a second recorder or a second UAV
of one id (exit 2, one line); a service that joins a run legitimately (a UAV whose clock is up)
is not refused (`zenswarm.lifecycle.run_id_conflict`)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, child_env, free_endpoint
from tests.helpers import with_t_max
from zenswarm import keys
from zenswarm.bus import Bus
from zenswarm.lifecycle import run_id_conflict

ALIVE = "zenswarm/v1/R/alive"


def test_a_launch_refuses_any_live_member_and_a_service_only_its_own_place() -> None:
    live = [f"{ALIVE}/clock/clock", f"{ALIVE}/uav/uav1"]
    assert run_id_conflict("R", "tcp/h:1", [], None) is None
    assert run_id_conflict("R", "tcp/h:1", live, None) == (
        "run id R is already live on tcp/h:1: 2 members (clock/clock, uav/uav1)"
    )
    assert run_id_conflict("R", "tcp/h:1", live, ("uav", "uav2")) is None  # joining a live clock
    assert run_id_conflict("R", "tcp/h:1", live, ("recorder", "recorder")) is None
    assert run_id_conflict("R", "tcp/h:1", live, ("uav", "uav1")) == (
        "run id R is already live on tcp/h:1: 1 member (uav/uav1)"
    )
    assert run_id_conflict("R", "tcp/h:1", live, ("clock", "clock2")) is not None  # one clock per run
    many = [f"{ALIVE}/uav/uav{n}" for n in range(7)]
    assert run_id_conflict("R", "e", many, None) == (
        "run id R is already live on e: 7 members (uav/uav0, uav/uav1, uav/uav2, uav/uav3, uav/uav4, …)"
    )


async def _members(endpoint: str, run_id: str) -> list[str]:
    async with Bus(endpoint) as bus:
        return await bus.alive(keys.all_alive(run_id))


@pytest.mark.zenoh
def test_a_second_launch_clock_recorder_or_uav_of_a_live_run_is_refused(tmp_path: Path) -> None:
    scenario = with_t_max(ROOT / "scenarios" / "t1.toml", 60.0, tmp_path)
    endpoint, run_id = free_endpoint(), "live-run"
    # --insecure: the second launch and the standalone services carry no credentials of the first run
    cli = [sys.executable, "-m", "zenswarm.cli", "launch", str(scenario), "--no-plots", "--run-id", run_id]
    cli.append("--insecure")
    # realtime at rate 2: the first run stays live for 30 s of wall time (the refused processes start
    # within it on a loaded host too), and costs little CPU
    first = subprocess.Popen(
        [*cli, "--out", str(tmp_path / "first"), "--listen", endpoint, "--mode", "realtime", "--rate", "2"],
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:  # polling the router: every member of the first run holds its token
            assert first.poll() is None, first.communicate()
            try:
                if len(asyncio.run(_members(endpoint, run_id))) == 4:  # 2 UAVs, clock, recorder
                    break
            except Exception:  # noqa: BLE001 (the router is not up yet)
                pass
            assert time.monotonic() < deadline, "the first run never became live"
            time.sleep(0.2)
        service = ["--scenario", str(scenario), "--run-id", run_id, "--connect", endpoint]
        second = {
            "launch": [*cli, "--out", str(tmp_path / "second"), "--connect", endpoint],
            "clock": [sys.executable, "-m", "zenswarm.sim_clock", *service],
            "recorder": [
                sys.executable,
                "-m",
                "zenswarm.analysis",
                "record",
                *service,
                "--out",
                str(tmp_path / "rec"),
            ],
            "uav": [sys.executable, "-m", "zenswarm.agents", *service, "--uav-id", "a1"],
        }
        procs = {
            name: subprocess.Popen(
                cmd, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            for name, cmd in second.items()
        }
        results = {name: (p.wait(60), p.communicate()[1]) for name, p in procs.items()}
        assert first.poll() is None, "the first run ended before the refusals: they prove nothing"
        _, first_err = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, first_err
    code, err = results["launch"]
    assert code == 2, err
    assert err.splitlines()[
        -1
    ] == f"zenswarm: error: run id {run_id} is already live on {endpoint}: 4 members " + (
        "(clock/clock, recorder/recorder, uav/a1, uav/b2)"
    )
    assert not (tmp_path / "second" / "pids.json").exists()  # nothing was started
    for name, member in (("clock", "clock/clock"), ("recorder", "recorder/recorder"), ("uav", "uav/a1")):
        code, err = results[name]
        assert code == 2, (name, err)
        assert err.endswith(f"error: run id {run_id} is already live on {endpoint}: 1 member ({member})\n"), (
            err
        )
        assert err.count("\n") == 1, err
    assert not (tmp_path / "rec").exists()  # the refused recorder wrote nothing
