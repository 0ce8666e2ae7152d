"""How every zenswarm service process lives and dies (UAV, clock, recorder).

`run_service(name, body)` runs the coroutine `body` under structured concurrency: SIGTERM/SIGINT
cancel it (so every `async with` closes its zenoh session cleanly: an open session hangs exit),
and with `watch_parent` it also stops when the process that started it has died, so a killed
launcher leaves no orphans. A `ServiceError` or a `BusError` (router unreachable, session lost)
is printed as one line and gives its `exit_code` (1; 2 for a refused authentication).
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from collections.abc import Awaitable, Callable

PARENT_POLL_S = 0.5


class ServiceError(RuntimeError):
    """The service cannot go on; the message says why (printed, exit code `exit_code`)."""

    exit_code = 1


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

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, on_signal, sig)
    parent = os.getppid()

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
