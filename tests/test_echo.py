"""`zenswarm echo`: a run's live messages as JSON lines, read as the read-only `observer`.

The bus test is the hand-made deployment (`zenswarm credentials`, a router with its ACL, `launch
--connect`) with `echo --credentials observer.json` beside it, and the observer's own puts (a
forged state, a forged Stop) that the router must drop."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import child_env, free_endpoint, wait_accepting
from tests.helpers import SYNTHETIC, with_t_max
from zenswarm import keys
from zenswarm.access import load_credentials, router_acl
from zenswarm.commands.echo import json_line
from zenswarm.messages import SCHEMA_VERSION, Stop, UavState, encode

CLI = [sys.executable, "-m", "zenswarm.cli"]


def state(sender: str = "a1", tick: int = 4) -> UavState:
    return UavState(SCHEMA_VERSION, "r", sender, tick, tick, tick / 10, "A", "fixed_wing",
                    (1.5, 2.0, 3.0), (5.0, 0.0, 0.0), (800.0, 0.0, 0.0))  # fmt: skip


def test_a_message_prints_as_one_json_line_with_its_type_and_named_fields() -> None:
    line = json_line("k/state/A/a1", encode(state()))
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    got = json.loads(line)
    assert got == {
        "key": "k/state/A/a1",
        "msg": {"type": "state", "v": 1, "run_id": "r", "sender": "a1", "seq": 4, "tick": 4, "t": 0.4,
                "swarm": "A", "uav_type": "fixed_wing", "pos": [1.5, 2.0, 3.0], "vel": [5.0, 0.0, 0.0],
                "goal": [800.0, 0.0, 0.0]},
    }  # fmt: skip


def test_a_foreign_payload_prints_as_an_error_line() -> None:
    got = json.loads(json_line("demo/x", b"hello"))
    assert got["key"] == "demo/x" and got["bytes"] == 5 and "not a zenswarm message" in got["error"]


def test_the_observer_reads_the_run_and_owns_no_key() -> None:
    acl = router_acl("r", [("A", "a1")])
    everyone = next(s for s in acl["subjects"] if s["id"] == "everyone")
    assert "observer" in everyone["usernames"]
    assert not any("observer" in s["usernames"] for s in acl["subjects"] if s["id"] != "everyone")


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        ([], "--credentials FILE"),
        (["--insecure", "bad key"], "not a key expression"),
        (["--insecure", "a/b*"], "must be * or **"),
        (["--insecure", "--count", "0"], "--count must be >= 1"),
        (["--insecure", "--run-id", "a/b"], "run id"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(extra: list[str], says: str) -> None:
    result = subprocess.run([*CLI, "echo", "--connect", "tcp/127.0.0.1:9", *extra],
                            env=child_env(), capture_output=True, text=True, timeout=60)  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and says in result.stderr, result.stderr


@pytest.mark.zenoh
def test_echo_prints_a_live_run_and_the_observer_cannot_forge(tmp_path: Path) -> None:
    scenario, secrets, run_id = with_t_max(SYNTHETIC[0], 1.0, tmp_path), tmp_path / "secrets", "echoed"
    made = subprocess.run([*CLI, "credentials", str(scenario), "--run-id", run_id, "--out", str(secrets)],
                          env=child_env(), capture_output=True, text=True, timeout=60)  # fmt: skip
    assert made.returncode == 0, made.stderr
    endpoint = free_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.router", "--listen", endpoint,
         "--auth", str(secrets / "router.json5")],
        env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    echo = None
    lines: list[dict[str, Any]] = []
    try:
        wait_accepting(endpoint, router)
        wrong = subprocess.run(
            [*CLI, "echo", "--connect", endpoint, "--credentials", str(secrets / "b2.json")],
            env=child_env(), capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert wrong.returncode == 2 and "this service is 'observer'" in wrong.stderr, wrong.stderr
        echo = subprocess.Popen(
            [*CLI, "echo", "--connect", endpoint, "--run-id", run_id,
             "--credentials", str(secrets / "observer.json")],
            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        reader = threading.Thread(
            target=lambda: lines.extend(json.loads(x) for x in echo.stdout), daemon=True
        )  # type: ignore[union-attr]
        reader.start()
        launch = subprocess.run(
            [*CLI, "launch", str(scenario), "--out", str(tmp_path / "run"), "--no-plots",
             "--connect", endpoint, "--secrets", str(secrets), "--run-id", run_id],
            env=child_env(), capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert launch.returncode == 0, launch.stderr
        # echo is subscribed (it printed the run): the observer forges, then the launcher's
        # credentials put a marker after it; once the marker is printed, nothing forged may be
        asyncio.run(_put_as(endpoint, secrets / "observer.json", run_id, forged=True))
        asyncio.run(_put_as(endpoint, secrets / "launcher.json", run_id, forged=False))
        deadline = time.monotonic() + 20
        while not any(x["msg"].get("reason") == "marker" for x in list(lines)):
            assert time.monotonic() < deadline, "the marker never came"
            time.sleep(0.05)
    finally:
        if echo is not None:
            echo.terminate()
        router.terminate()
        router.wait(10)
    assert echo is not None
    _out, err = echo.communicate(timeout=20)
    assert echo.returncode == 143, err  # (terminated)
    msgs = [line["msg"] for line in lines]
    states = [m for m in msgs if m["type"] == "state"]
    assert {m["sender"] for m in states} == {"a1", "b2"}
    assert max(m["tick"] for m in states) == 10  # 1 s at dt 0.1: ticks 0..10
    assert [m["reason"] for m in msgs if m["type"] == "stop"] == ["t_max", "marker"]
    assert not [m for m in msgs if m["tick"] == 999], "a put of the observer was delivered"
    assert all(line["key"].startswith(keys.run_root(run_id) + "/") for line in lines)


async def _put_as(endpoint: str, credentials: Path, run_id: str, *, forged: bool) -> None:
    """`forged`: the observer puts a state of a1 and a Stop of the clock (tick 999), both denied;
    else the launcher puts a marker on its own control key."""
    from zenswarm.access import Auth
    from zenswarm.bus import Bus

    async with Bus(endpoint, auth=Auth(load_credentials(credentials))) as bus:
        if forged:
            bus.publish(keys.state(run_id, "A", "a1"), encode(state("a1", 999)))
            stop = Stop(SCHEMA_VERSION, run_id, "clock", 0, 999, 99.9, "forged")
            bus.publish(keys.control(run_id, "clock", keys.CLOCK_ID), encode(stop))
        else:
            marker = Stop(SCHEMA_VERSION, run_id, "launcher", 0, 11, 1.1, "marker")
            bus.publish(keys.control(run_id, "launcher", "launcher"), encode(marker))
