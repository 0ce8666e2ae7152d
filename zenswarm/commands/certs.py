"""Make a throw-away CA and TLS certificates for a multi-host run (`launch --tls DIR`).

DIR (new) gets ca.pem, router.pem/.key for --hosts (the names and addresses the clients connect
to) and a client certificate per principal: --names, or every principal of --scenario (its UAV
ids, clock, recorder, launcher). Private keys are mode 0600 from creation; copy to each host only
ca.pem and that host's own .pem/.key. The CA's key is not kept.
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "make a throw-away CA, the router's and every principal's TLS certificates"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="DIR", help="new folder for the certificates")
    parser.add_argument(
        "--hosts",
        default="localhost,127.0.0.1",
        metavar="H1,H2",
        help="router names and addresses, comma-separated (default: localhost,127.0.0.1)",
    )
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--names", metavar="N1,N2", help="client principals, comma-separated")
    who.add_argument("--scenario", type=Path, help="every principal of this scenario's run")
    parser.add_argument("--days", type=int, default=30, help="validity in days (default 30)")


def run(args: argparse.Namespace) -> int:
    from zenswarm.access import AccessError, principals
    from zenswarm.bounds import name_problem
    from zenswarm.commands.common import bad_input
    from zenswarm.scenario import ScenarioError, load_scenario

    hosts = [h for h in args.hosts.split(",") if h]
    if not hosts:
        return bad_input("--hosts: give at least one host name or address")
    if not 1 <= args.days <= 3650:
        return bad_input(f"--days must be in 1..3650, got {args.days}")
    try:
        if args.scenario is not None:
            names = list(principals(load_scenario(args.scenario).ids))
        else:
            names = [n for n in args.names.split(",") if n]
    except (ScenarioError, AccessError) as exc:
        return bad_input(str(exc))
    for name in names:
        problem = name_problem(name)
        if problem is not None:
            return bad_input(f"--names: {problem}")
    if args.dir.exists():
        return bad_input(f"{args.dir}: exists; give a new folder")
    from zenswarm.launch.certs import make_certs

    try:
        files = make_certs(args.dir, hosts, names, days=args.days)
    except (OSError, ValueError) as exc:
        return bad_input(f"{args.dir}: {getattr(exc, 'strerror', None) or exc}")
    print(f"wrote {len(files)} files to {args.dir}/ (router for {', '.join(hosts)}; {len(names)} clients)")
    return 0
