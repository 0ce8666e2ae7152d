"""Print the live messages of a run as JSON lines, as `ros2 topic echo` does.

Subscribes on the router at --connect to KEY (default: every key of --run-id, or every run) and
prints one JSON object per sample, as it arrives: `{"key": ..., "msg": {"type": tag, field: value,
...}}`; a payload that is not a zenswarm message prints as `{"key": ..., "error": ..., "bytes": n}`.
It only reads (the run's `observer` principal: --credentials FILE, or --insecure for a run
without authentication), so it changes nothing in the run. Stops after --count messages, or on
Ctrl-C; exits 1 when the session is lost, 2 on bad input (a refused session too).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from typing import IO

from zenswarm import keys
from zenswarm.access import AccessError, Auth

HELP = "print a run's live messages as JSON lines (like ros2 topic echo)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from zenswarm.commands import observe

    parser.add_argument(
        "key",
        nargs="?",
        metavar="KEY",
        help="key expression (default: --run-id's root/**, else zenswarm/v1/**)",
    )
    parser.add_argument("--run-id", help="the run to echo (its keys, when no KEY is given)")
    parser.add_argument("--count", type=int, metavar="N", help="stop after N messages")
    observe.add_arguments(parser)


def json_line(key: str, payload: bytes) -> bytes:
    """One sample as a JSON line (pure)."""
    import msgspec

    from zenswarm.messages import DECODER, to_json_dict

    try:
        msg = DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        line: dict[str, object] = {
            "key": key,
            "error": f"not a zenswarm message: {exc}",
            "bytes": len(payload),
        }
    else:
        line = {"key": key, "msg": to_json_dict(msg)}
    return msgspec.json.encode(line) + b"\n"


def run(args: argparse.Namespace) -> int:
    from zenswarm.commands import observe
    from zenswarm.commands.common import bad_input

    if args.count is not None and args.count < 1:
        return bad_input(f"--count must be >= 1, got {args.count}")
    try:
        key = args.key or (f"{keys.run_root(args.run_id)}/**" if args.run_id else f"{keys.PREFIX}/**")
        auth = observe.auth(args)
    except (AccessError, keys.KeyChunkError) as exc:
        return bad_input(str(exc))
    problem = observe.key_expr_problem(key)
    if problem is not None:
        return bad_input(f"KEY: {problem}")
    from zenswarm.lifecycle import run_service

    return asyncio.run(run_service("zenswarm echo", lambda: echo(args.connect, key, auth, args.count)))


async def echo(
    endpoint: str, key: str, auth: Auth | None, count: int | None, out: IO[bytes] | None = None
) -> int:
    from zenswarm.bus import Bus

    stream = out or sys.stdout.buffer
    n = 0
    async with Bus(endpoint, auth=auth) as bus:
        async for sample in bus.subscribe(key):
            try:
                stream.write(json_line(sample.key, sample.payload))
                stream.flush()
            except BrokenPipeError:  # (`zenswarm echo ... | head`)
                return 0
            n += 1
            if count is not None and n >= count:
                return 0
    return 0
