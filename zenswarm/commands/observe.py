"""The flags and checks that `echo` and `view` share: a read-only session (the run's `observer`
principal) on a router that runs elsewhere."""

from __future__ import annotations

import argparse
import re

from zenswarm.access import AccessError, Auth, add_auth_arguments, auth_from_args

OBSERVER = "observer"
_KEY_EXPR = re.compile(r"[^\s/#?$]+(/[^\s/#?$]+)*")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--connect", required=True, metavar="ENDPOINT", help="the run's router (tcp/HOST:PORT)"
    )
    add_auth_arguments(parser)
    parser.add_argument(
        "--insecure", action="store_true", help="the router runs without authentication (launch --insecure)"
    )


def key_expr_problem(key_expr: str) -> str | None:
    """Why `key_expr` is not a zenoh key expression a subscriber can declare, or None."""
    if len(key_expr) > 1024 or not _KEY_EXPR.fullmatch(key_expr):
        return f"{key_expr[:60]!r} is not a key expression (chunks split by '/', none empty; no space, # ? $)"
    for chunk in key_expr.split("/"):
        if "*" in chunk and chunk not in ("*", "**"):
            return f"{key_expr[:60]!r}: a chunk with '*' must be * or ** (zenoh's canonical form)"
    return None


def auth(args: argparse.Namespace) -> Auth | None:
    """The observer's `Auth` from the flags (None: --insecure); raises `AccessError` on bad input."""
    from zenswarm.commands.launch import endpoint_problem

    problem = endpoint_problem(args.connect, tls=args.tls is not None)
    if problem is not None:
        raise AccessError(f"--connect: {problem}")
    if args.insecure:
        if args.credentials is not None or args.tls is not None:
            raise AccessError("--insecure turns authentication off: give no --credentials or --tls with it")
        return None
    if args.credentials is None:
        raise AccessError(
            f"give --credentials FILE (the run's {OBSERVER}.json, from its secrets folder or "
            "zenswarm credentials) or --insecure"
        )
    return auth_from_args(args, OBSERVER)
