"""`python -m zenswarm.router --listen tcp/127.0.0.1:7447`: run the embedded zenoh router.

The router is a Python zenoh session in mode "router" (zenohd is not available here); it routes
every client's traffic, so a later ACL on it sees and can restrict all of it. It lives here, not in
`zenswarm.broker_config` (the config files only), so that the bus imports the configs one-way.
With `--watch-parent` (as `zenswarm launch` starts it) it stops when the process that started it
dies, like the other services (`zenswarm.lifecycle.die_with_parent`).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections.abc import Sequence

from zenswarm import broker_config
from zenswarm.lifecycle import PARENT_POLL_S, ServiceError, die_with_parent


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
    if args.print_config_dir:
        print(broker_config.path("router.json5").parent)
        return 0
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
        run_router(args.listen, config=args.config, stop=stop)
    except KeyboardInterrupt:
        return 0
    except RuntimeError as exc:
        print(f"router: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
