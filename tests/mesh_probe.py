"""`python -m tests.mesh_probe` (run inside a namespace by tests/test_mesh.py): one client of a mesh.

sub ENDPOINT CREDENTIALS KEY_EXPR SECONDS   prints `ready`, then after SECONDS one line per
                                            distinct key it received
pub ENDPOINT CREDENTIALS SECONDS KEY...     puts b"probe" on each KEY every 0.1 s for SECONDS
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

from zenswarm.access import Auth, load_credentials
from zenswarm.bus import Bus


async def sub(endpoint: str, creds: Path, key_expr: str, seconds: float, until: str) -> None:
    async with Bus(endpoint, auth=Auth(load_credentials(creds))) as bus:
        subscription = bus.subscribe(key_expr)
        print("ready", flush=True)
        got: set[str] = set()
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while (left := end - loop.time()) > 0:
            try:
                got.add((await subscription.next(left)).key)
            except TimeoutError:
                break
            if until in got:
                break
    for key in sorted(got):
        print(key, flush=True)


async def pub(endpoint: str, creds: Path, seconds: float, keys: list[str]) -> None:
    async with Bus(endpoint, auth=Auth(load_credentials(creds))) as bus:
        for _ in range(int(seconds / 0.1)):
            for key in keys:
                bus.publish(key, b"probe")
            await asyncio.sleep(0.1)


def main(argv: list[str]) -> None:
    if argv[0] == "sub":
        asyncio.run(sub(argv[1], Path(argv[2]), argv[3], float(argv[4]), argv[5]))
    else:
        asyncio.run(pub(argv[1], Path(argv[2]), float(argv[3]), argv[4:]))


if __name__ == "__main__":
    main(sys.argv[1:])
