"""How a service process reports a failure: one line on stderr and exit code 1, no traceback."""

from __future__ import annotations

import asyncio
import os

import pytest

from zenswarm.bus import BusError
from zenswarm.lifecycle import PARENT_ENV, ServiceError, run_service


@pytest.mark.parametrize("error", [ServiceError, BusError])
def test_a_service_or_bus_error_is_one_line_and_exit_code_1(
    error: type[Exception], capsys: pytest.CaptureFixture[str]
) -> None:
    # A BusError (router unreachable, session lost) used to escape the task group as an
    # ExceptionGroup traceback: the `except BusError` around asyncio.run in each __main__ never matched.
    async def body() -> int:
        raise error("cannot connect to the zenoh router at tcp/127.0.0.1:1")

    assert asyncio.run(run_service("clock", body)) == 1
    assert capsys.readouterr().err == "clock: error: cannot connect to the zenoh router at tcp/127.0.0.1:1\n"


def test_a_service_whose_launcher_is_already_gone_exits_at_once(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Orphaned before it could watch: the parent the launcher named is not its parent any more."""
    ran = []

    async def body() -> int:
        ran.append(True)
        return 0

    gone = os.getppid() + 1
    monkeypatch.setenv(PARENT_ENV, str(gone))
    assert asyncio.run(run_service("uav u1", body, watch_parent=True)) == 1
    assert not ran
    assert capsys.readouterr().err == f"uav u1: error: parent process {gone} is gone\n"
