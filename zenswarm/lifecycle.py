"""How every zenswarm service process lives and dies (UAV, clock, recorder).

`run_service(name, body)` runs the coroutine `body` under structured concurrency: SIGTERM/SIGINT
cancel it (so every `async with` closes its zenoh session cleanly: an open session hangs exit),
and with `watch_parent` it also stops when the process that started it has died, so a killed
launcher leaves no orphans: on Linux the kernel sends it SIGTERM at once (`die_with_parent`,
prctl PR_SET_PDEATHSIG), elsewhere a poll of the parent's pid notices within `PARENT_POLL_S`. A
`ServiceError` or a `BusError` (router unreachable, session lost) is printed as one line and gives
its `exit_code` (1; 2 for a router that is not there, a refused authentication or a `RunIdTaken`).

`run_id_conflict` decides whether a process may join a run, given the liveliness tokens already
live under its run id: a launch starts a run only if it has no live member at all; a standalone
service joins one unless its own role and id are taken (a UAV may join a run whose clock is up;
a second clock, a second recorder or a second UAV of one id may not).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import sys
from collections.abc import Awaitable, Callable, Sequence

PARENT_POLL_S = 0.5
PARENT_ENV = "ZENSWARM_PARENT_PID"
"""Set by the launcher to its pid: a child that finds another parent was orphaned before it looked."""
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> int:
    """Have the kernel send this process SIGTERM when its parent dies (Linux; elsewhere nothing) and
    return the parent's pid, for a poll. Raises ServiceError if the parent the launcher named in
    `PARENT_ENV` is already gone."""
    parent = os.getppid()
    expected = os.environ.get(PARENT_ENV, "")
    if expected.isdigit() and int(expected) != parent:
        raise ServiceError(f"parent process {expected} is gone")
    if sys.platform == "linux":
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:  # it died before the request: the kernel will not signal us
            raise ServiceError(f"parent process {parent} is gone")
    return parent


def raise_open_files_limit() -> int:
    """Raise this process's soft limit of open files to its hard limit (children inherit it) and
    return the soft limit now in force. A router holds a socket per session and a UAV process ≈ 3
    descriptors per agent: a soft limit of 1024 (common) would cap a run at about 1000 UAVs."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != hard:
        with contextlib.suppress(ValueError, OSError):  # (a hard limit above the kernel's nr_open)
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


JOIN_TIMEOUT_S = 120.0
JOIN_S_PER_UAV = 0.4
"""How long the clock and the launcher wait for every UAV to join: agents of a process join one
after the other, and a thousand took over 120 s on a loaded 2-core host."""


def join_timeout_s(n_uavs: int) -> float:
    return max(JOIN_TIMEOUT_S, JOIN_S_PER_UAV * n_uavs)


_UNIQUE_ROLES = ("clock", "recorder")
"""Roles of which a run has one member whatever its id."""


class ServiceError(RuntimeError):
    """The service cannot go on; the message says why (printed, exit code `exit_code`)."""

    exit_code = 1


class RunIdTaken(ServiceError):
    """The run id (or this member's place in it) is already live on the router: bad input."""

    exit_code = 2


def run_id_conflict(
    run_id: str, endpoint: str, alive: Sequence[str], member: tuple[str, str] | None = None
) -> str | None:
    """Why joining run `run_id` is refused, or None. `alive`: the keys of its live liveliness
    tokens (`.../alive/{role}/{id}`); `member`: the (role, id) of a joining service, None for a
    launch (which refuses any live member)."""
    members = sorted("/".join(k.rsplit("/", 2)[-2:]) for k in alive)
    if member is None:
        taken = members
    else:
        role, member_id = member
        unique = role in _UNIQUE_ROLES
        taken = [m for m in members if m == f"{role}/{member_id}" or (unique and m.startswith(f"{role}/"))]
    if not taken:
        return None
    shown = ", ".join(taken[:5]) + (", …" if len(taken) > 5 else "")
    n = len(taken)
    return f"run id {run_id} is already live on {endpoint}: {n} member{'s' * (n != 1)} ({shown})"


async def run_service(name: str, body: Callable[[], Awaitable[int]], *, watch_parent: bool = False) -> int:
    """Run `body()` to completion; returns its exit code, 128+signal, or a `ServiceError`'s."""
    loop = asyncio.get_running_loop()
    main = asyncio.current_task()
    assert main is not None
    signalled: list[int] = []
    failures: list[str] = []

    def on_signal(sig: int) -> None:
        if not signalled:
            signalled.append(sig)
            main.cancel()

    try:
        parent = die_with_parent() if watch_parent else os.getppid()
    except ServiceError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 1
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, on_signal, sig)

    async def work() -> int:
        try:
            return await body()
        except ServiceError as exc:  # a BusError too (outside the task group it would come wrapped)
            failures.append(str(exc))
            return exc.exit_code

    async def orphan_guard(task: asyncio.Task[int]) -> None:
        while os.getppid() == parent:
            await asyncio.sleep(PARENT_POLL_S)
        failures.append(f"parent process {parent} is gone")
        task.cancel()

    try:
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(work(), name=name)
            if watch_parent:
                guard = tg.create_task(orphan_guard(task), name=f"{name}.parent")
                task.add_done_callback(lambda _t: guard.cancel())
        code = 1 if task.cancelled() else task.result()
    except asyncio.CancelledError:
        if signalled:
            return 128 + signalled[0]
        raise
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)
    for failure in failures:
        print(f"{name}: error: {failure}", file=sys.stderr)
    return code
