"""The recording of a real distributed run survives its recorder: a recorder killed (SIGKILL) mid-run
and restarted with the same arguments continues the same `states.log`, nothing written is lost or
duplicated and the gap is named; a full disk stops the recorder with an error naming the file and
the cause, and `launch` reports it. Services are started by hand (router, recorder, clock, UAVs),
as on separate hosts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from tests.test_distributed import recorded_ticks, run_launch, wait_for
from tests.test_recording import small_disk
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.analysis.recorder import LOG_FILE, read_log
from zenswarm.engine import simulate
from zenswarm.messages import UavState
from zenswarm.scenario import load_scenario

pytestmark = pytest.mark.zenoh

SCENARIO = ROOT / "scenarios" / "paper-1.toml"
RUN = "restart-1"


def service(module: str, *args: str, log: Path) -> subprocess.Popen[bytes]:
    with open(log, "ab") as fh:
        return subprocess.Popen(
            [sys.executable, "-m", module, *args], env=child_env(), stdout=fh, stderr=subprocess.STDOUT
        )


def stop(procs: Iterator[subprocess.Popen[bytes]] | list[subprocess.Popen[bytes]]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


@pytest.mark.slow
def test_a_recorder_killed_and_restarted_mid_run_continues_one_recording(router: str, tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIO)
    out = tmp_path / "run"
    common = ["--scenario", str(SCENARIO), "--run-id", RUN, "--connect", router]
    record = ["record", *common, "--out", str(out), "--mode", "lockstep", "--no-plots"]
    out.mkdir()
    procs = [service("zenswarm.analysis", *record, log=tmp_path / "recorder-1.log")]
    try:
        clock = [*common, "--wait-for", "recorder/recorder"]
        procs.append(service("zenswarm.sim_clock", *clock, log=tmp_path / "clock.log"))
        for u in scenario.ids:
            procs.append(service("zenswarm.agents", *common, "--uav-id", u, log=tmp_path / f"{u}.log"))
        wait_for(lambda: recorded_ticks(out) >= 100, 90, "100 recorded ticks")
        os.kill(procs[0].pid, signal.SIGKILL)
        procs[0].wait()
        before = read_log(out / LOG_FILE)
        killed_at = recorded_ticks(out)
        restarted = service("zenswarm.analysis", *record, log=tmp_path / "recorder-2.log")
        procs.append(restarted)
        assert restarted.wait(150) == 0, (tmp_path / "recorder-2.log").read_text()
        assert procs[1].wait(30) == 0, (tmp_path / "clock.log").read_text()
    finally:
        stop(procs)
    err = (tmp_path / "recorder-2.log").read_text()
    assert f"continuing {out / LOG_FILE}" in err

    log = read_log(out / LOG_FILE)
    assert log.header == before.header and len(log.restarts) == 1
    assert log.messages[: len(before.messages)] == before.messages  # nothing written is lost
    assert log.restarts == [len(before.messages)]
    states = [(m.tick, m.sender) for m in log.messages if isinstance(m, UavState)]
    assert len(states) == len(set(states))  # nor duplicated
    assert len(log.losses) <= 1 and all(x.records == 1 for x in log.losses)  # the torn record of the kill

    # the trajectory covers the ticks before and after the gap, bit-equal to the engine's there
    traj = read_trajectory(out / "trajectory.npz")
    engine = simulate(scenario)
    assert traj.steps == engine.steps
    present = np.isfinite(traj.position[:, :, 0]).any(axis=1)
    recorded = np.flatnonzero(present)
    assert recorded[0] == 0 and recorded[-1] == engine.steps
    missing = np.flatnonzero(~present)
    assert len(missing) > 0 and missing[0] == killed_at + 1  # the gap starts after the last state kept
    kept = np.isfinite(traj.position)  # the ticks of the kill and of the restart may be partial
    assert np.array_equal(traj.position[kept], engine.position[kept])
    whole = slice(0, killed_at)  # before the kill: every state
    assert np.array_equal(traj.position[whole], engine.position[whole], equal_nan=True)

    metrics = json.loads((out / "metrics.json").read_text())
    rec = metrics["recording"]
    assert rec["restarts"] == [{"after_tick": killed_at}]
    assert rec["gaps"] == [{"ticks": [int(missing[0]), int(missing[-1])], "t_s": rec["gaps"][0]["t_s"]}]
    assert missing[-1] - missing[0] + 1 == len(missing)  # one gap
    assert metrics["min_inter_swarm_distance_m"] > 15.0

    report = subprocess.run(
        [sys.executable, "-m", "zenswarm.cli", "report", str(out), "--no-plots"],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert report.returncode == 0, report.stderr
    named = f"1 recorder restart(s) (after tick {killed_at}); no states in ticks {missing[0]}-{missing[-1]}"
    assert named in report.stderr


@pytest.mark.slow
def test_a_full_disk_stops_the_recorder_naming_the_file_and_launch_reports_it(tmp_path: Path) -> None:
    with small_disk(tmp_path / "disk", "256k") as disk:
        out = disk / "run"
        result = run_launch(SCENARIO, out)
        assert result.returncode == 1, result.stderr
        assert "No space left on device (ENOSPC)" in result.stderr
        assert f"{out / LOG_FILE}: write failed" in result.stderr
        assert "recorded data kept in" in result.stderr
        log = read_log(out / LOG_FILE)
    assert len(log.messages) > 100 and len(log.losses) <= 1
