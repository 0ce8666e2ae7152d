"""`python -m broker_config router --listen tcp/127.0.0.1:7447`: run the embedded zenoh router.

The router is a Python zenoh session in mode "router" (zenohd is not available here); it routes
every client's traffic, so a later ACL on it sees and can restrict all of it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m broker_config", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    router = sub.add_parser("router", help="run the zenoh router until SIGTERM/SIGINT")
    router.add_argument(
        "--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT", help="endpoint to listen on"
    )
    router.add_argument("--config", default="router.json5", help="config name in broker_config/")
    sub.add_parser("path", help="print the directory of the config files")
    args = parser.parse_args(argv)
    if args.command == "path":
        from broker_config import path

        print(path("router.json5").parent)
        return 0
    from zenswarm.bus import run_router

    try:
        run_router(args.listen, config=args.config)
    except KeyboardInterrupt:
        return 0
    except RuntimeError as exc:
        print(f"router: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
