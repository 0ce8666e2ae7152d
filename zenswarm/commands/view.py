"""Serve a live view of a run for a browser on this host: the UAVs in 3D coloured by swarm, the
closest inter-swarm pair and its distance, sim time and tick rate (rerun's web viewer, served
from this process; `pip install 'zenswarm[view]'`).

It subscribes on the router at --connect to run --run-id as a read-only principal (`observer`:
--credentials FILE from the run's secrets folder or `zenswarm credentials`; --insecure for a run
without authentication), publishes nothing, and prints the page's address. `zenswarm launch
--view` starts it for its own run. Runs until Ctrl-C; exits 2 on bad input (a port taken, rerun
missing, a refused session), 1 when the session is lost.
"""

from __future__ import annotations

import argparse
import asyncio

from zenswarm import keys
from zenswarm.access import AccessError
from zenswarm.commands.live import add_port_arguments, port_problem

HELP = "serve a live 3D view of a run in the browser (rerun's web viewer)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from zenswarm.commands import observe

    parser.add_argument("--run-id", required=True, help="the run to show")
    observe.add_arguments(parser)
    add_port_arguments(parser)
    parser.add_argument("--watch-parent", action="store_true", help="exit when the parent process dies")


def run(args: argparse.Namespace) -> int:
    from zenswarm.commands import observe
    from zenswarm.commands.common import bad_input

    problem = port_problem(args)
    if problem is not None:
        return bad_input(problem)
    try:
        keys.check_chunk(args.run_id, "run id")
        auth = observe.auth(args)
    except (AccessError, keys.KeyChunkError) as exc:
        return bad_input(str(exc))
    from zenswarm.analysis.viewer import ViewConfig, view_run
    from zenswarm.lifecycle import run_service

    cfg = ViewConfig(args.connect, args.run_id, auth, args.view_port, args.view_grpc_port)
    return asyncio.run(run_service("zenswarm view", lambda: view_run(cfg), watch_parent=args.watch_parent))
