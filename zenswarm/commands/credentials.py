"""Write a run's credentials for a hand-made deployment (docker compose, several hosts).

DIR gets what `zenswarm launch` makes for itself in <out>/secrets/: router.json5 (usrpwd, the
run's ACL; `python -m zenswarm.router --auth DIR/router.json5`), users.txt and one
<principal>.json per UAV id, clock, recorder and launcher (`--credentials DIR/uav3.json`). The
ACL pins the run id, so the services must be started with the same --run-id. Folder 0700, files
0600; the passwords are fresh each time: re-run it for every deployment and delete DIR after.
--mesh: one router per host, meshed as a star (`python -m zenswarm.router --auth
DIR/router.json5` on the hub, `... --connect tcp/HUB:7447` on every other host; README
"Several hosts"); router.json5 then also holds the router principal's password.
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "write a run's router config and per-service credentials (for docker or several hosts)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file")
    parser.add_argument("--run-id", required=True, help="run id the services will use")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="new folder for the secrets")
    parser.add_argument(
        "--router-sees",
        type=Path,
        metavar="PATH",
        help="DIR's path as the router will see it (a container mount); default: DIR",
    )
    parser.add_argument(
        "--tls", type=Path, metavar="CERTS", help="certificates folder (as the router sees it): TLS listener"
    )
    parser.add_argument(
        "--mesh", action="store_true", help="one router per host, linked as a star (README: Several hosts)"
    )


def run(args: argparse.Namespace) -> int:
    from zenswarm import keys
    from zenswarm.access import AccessError
    from zenswarm.bounds import name_problem
    from zenswarm.commands.common import bad_input
    from zenswarm.launch.secrets import write_secrets
    from zenswarm.scenario import ScenarioError, load_scenario

    problem = name_problem(args.run_id)
    if problem is not None:
        return bad_input(f"--run-id: {problem}")
    if args.out.exists():
        return bad_input(f"--out {args.out}: exists; give a new folder")
    try:
        scenario = load_scenario(args.scenario)
        for u in scenario.uavs:
            keys.state(args.run_id, u.swarm, u.id)
        s = write_secrets(
            args.out, args.run_id, scenario, tls_dir=args.tls, router_sees=args.router_sees, mesh=args.mesh
        )
    except (ScenarioError, AccessError, keys.KeyChunkError) as exc:
        return bad_input(str(exc))
    except OSError as exc:
        return bad_input(f"--out {args.out}: {exc.strerror}")
    print(f"wrote {s.router_config} and {len(s.credentials)} credentials files to {args.out}/")
    return 0
