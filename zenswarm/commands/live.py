"""The live view's flags and its start as a child of `zenswarm launch --view` (`zenswarm view`
is the command itself)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from zenswarm.launch.supervisor import Supervisor

WEB_PORT = 9090
GRPC_PORT = 9876


def add_port_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--view-port",
        type=int,
        default=WEB_PORT,
        metavar="PORT",
        help=f"the page's port (default {WEB_PORT})",
    )
    parser.add_argument(
        "--view-grpc-port",
        type=int,
        default=GRPC_PORT,
        metavar="PORT",
        help=f"the port of the data stream the page reads (default {GRPC_PORT})",
    )


def port_problem(args: argparse.Namespace) -> str | None:
    for flag, port in (("--view-port", args.view_port), ("--view-grpc-port", args.view_grpc_port)):
        if not 1 <= port <= 65535:
            return f"{flag}: {port} is not in 1..65535"
    if args.view_port == args.view_grpc_port:
        return "--view-port and --view-grpc-port must differ"
    return None


def view_problem(args: argparse.Namespace) -> str | None:
    """Why `launch --view` cannot serve a view (bad ports, rerun not installed), or None."""
    import importlib.util

    if importlib.util.find_spec("rerun") is None:
        return "--view needs rerun: pip install 'zenswarm[view]'"
    return port_problem(args)


def start_view(
    sup: Supervisor, args: argparse.Namespace, endpoint: str, run_id: str, auth: list[str]
) -> None:
    """Start the view of a launch as one of its children and print the page's address."""
    from zenswarm.analysis.viewer import grpc_uri, page_url

    ports = ["--view-port", str(args.view_port), "--view-grpc-port", str(args.view_grpc_port)]
    view_args = ["view", "--connect", endpoint, "--run-id", run_id, *ports, *auth, "--watch-parent"]
    sup.start("view", "view", "zenswarm.cli", view_args)
    print(f"live view: {page_url(args.view_port, grpc_uri(args.view_grpc_port))}", flush=True)
