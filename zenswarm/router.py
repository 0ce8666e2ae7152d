"""`python -m zenswarm.router --listen tcp/127.0.0.1:7447 --auth FILE`: run the embedded zenoh router.

The router is a Python zenoh session in mode "router" (zenohd is not available here); it routes
every client's traffic, so its ACL sees and restricts all of it. `--auth FILE` is the run's
generated config (`zenswarm launch` writes it to `<out>/secrets/router.json5`, `zenswarm
credentials` for a hand-made deployment): usrpwd dictionary, ACL and TLS files, inserted over
`router.json5`. Without it the router refuses to start unless `--insecure` (no auth, no ACL).
It lives here, not in `zenswarm.broker_config` (the config files only), so that the bus imports
the configs one-way.
With `--watch-parent` (as `zenswarm launch` starts it) it stops when the process that started it
dies, like the other services (`zenswarm.lifecycle.die_with_parent`).
Several hosts (`zenswarm credentials --mesh`): the hub runs without `--connect` and takes the hub's
Zenoh id from the file; every other router gets `--connect tcp/HUB:PORT` and opens that link as
the router principal (README "Several hosts").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from zenswarm import broker_config
from zenswarm.access import INSECURE_WARNING, AccessError, exposure_warning, hub_zid_of
from zenswarm.files import read_input
from zenswarm.lifecycle import PARENT_POLL_S, ServiceError, die_with_parent, raise_open_files_limit


def load_overrides(path: Path) -> dict[str, Any]:
    """The generated router config `path` (JSON, a JSON5 subset); raises `AccessError` in one line."""
    try:
        data = json.loads(read_input(path, AccessError))
    except json.JSONDecodeError as exc:
        raise AccessError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict) or not {"transport", "access_control"} <= set(data):
        raise AccessError(f"{path}: expected an object with `transport` and `access_control`")
    return data


def config_paths(overrides: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """`overrides` as zenoh config paths to its leaves (`{"transport": {"auth": A}}` gives
    `{"transport/auth": A}`, recursively; lists are leaves): zenoh replaces the whole section it is
    given, so inserting `transport` would drop router.json5's own transport settings."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out |= config_paths(value, f"{path}/")
        else:
            out[path] = value
    return out


def _mesh_problem(path: Path, overrides: dict[str, Any], connect: str | None) -> str | None:
    """Why `--connect` cannot link this router with `path`'s config, or None."""
    if connect and hub_zid_of(overrides) is None:
        return f"{path}: no mesh in it (--connect needs a config from `zenswarm credentials --mesh`)"
    return None


def _watch_parent(parent: int, stop: threading.Event) -> None:
    """Set `stop` once the parent `parent` is gone (where no PR_SET_PDEATHSIG did it already)."""
    while os.getppid() == parent:
        if stop.wait(PARENT_POLL_S):
            return
    print(f"router: error: parent process {parent} is gone", file=sys.stderr)
    stop.set()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m zenswarm.router", description=__doc__)
    parser.add_argument(
        "--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT", help="endpoint to listen on"
    )
    parser.add_argument(
        "--auth", type=Path, metavar="FILE", help="generated router config: users, ACL (and TLS)"
    )
    parser.add_argument("--insecure", action="store_true", help="no authentication, no ACL")
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="the hub router of a mesh to link with (zenswarm credentials --mesh)",
    )
    parser.add_argument(
        "--config",
        default="router.json5",
        choices=broker_config.NAMES,
        help="config in zenswarm.broker_config",
    )
    parser.add_argument("--watch-parent", action="store_true", help="exit when the parent process dies")
    parser.add_argument(
        "--print-config-dir", action="store_true", help="print the directory of the config files and exit"
    )
    args = parser.parse_args(argv)
    raise_open_files_limit()  # one socket per session
    if args.print_config_dir:
        print(broker_config.path("router.json5").parent)
        return 0
    if (args.auth is None) == (not args.insecure):
        print("router: error: give --auth FILE (users and ACL) or --insecure, not both", file=sys.stderr)
        return 2
    overrides = None
    if args.auth is not None:
        try:
            overrides = load_overrides(args.auth)
        except AccessError as exc:
            print(f"router: error: {exc}", file=sys.stderr)
            return 2
        problem = _mesh_problem(args.auth, overrides, args.connect)
        if problem is not None:
            print(f"router: error: {problem}", file=sys.stderr)
            return 2
        hub = hub_zid_of(overrides)
        if hub is not None and not args.connect:
            overrides["id"] = hub  # the one the leaves' ACL knows the hub by
    else:
        print(f"router: {INSECURE_WARNING}", file=sys.stderr)
    warning = exposure_warning(args.listen)
    if warning is not None:
        print(f"router: {warning}", file=sys.stderr)
    stop = threading.Event()
    if args.watch_parent:
        try:
            parent = die_with_parent()
        except ServiceError as exc:
            print(f"router: error: {exc}", file=sys.stderr)
            return 1
        threading.Thread(target=_watch_parent, args=(parent, stop), daemon=True).start()
    from zenswarm.bus import run_router

    try:
        connect = [args.connect] if args.connect else []
        paths = None if overrides is None else config_paths(overrides)
        run_router(args.listen, paths, config=args.config, stop=stop, connect=connect)
    except KeyboardInterrupt:
        return 0
    except ValueError as exc:
        print(f"router: error: {args.auth}: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"router: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
