"""Fly a scenario on the distributed runtime: one OS process per UAV over a zenoh router.

Starts the embedded router (unless --connect), the recorder, the clock and one process per UAV,
waits for every UAV to join, shows progress, and writes the same outputs as `simulate` (plus the
recording states.log, logs/ and pids.json). Authentication and access control are on: every
process gets its own fresh password in <out>/secrets/ (removed when the run ends) and the router
lets each put only on its own keys (--insecure: off). On a crash of any part, Ctrl-C or SIGTERM
(also while it is still starting them) it stops every process it started and exits non-zero,
naming what failed: the router first when it is gone, stopped or unreachable (the others fail
because of it), then a stopped part, then the part that exited, then a UAV the clock lost.
Recorded data is kept. With --connect it first refuses (exit 2) a run id that already has a live
member on that router. Every child dies with the launcher (`--watch-parent`). A realtime run that
did not keep up (metrics.json `realtime.overloaded`) prints a warning, and with --strict exits 3.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import secrets
import signal
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, get_args

from zenswarm.access import (
    INSECURE_WARNING,
    AccessError,
    Auth,
    exposure_warning,
    load_credentials,
    principals,
    tls_files,
)
from zenswarm.broker_config import LEASE_ENV
from zenswarm.launch.secrets import ROUTER_CONFIG, Secrets, remove_secrets, write_secrets
from zenswarm.launch.supervisor import (
    Binding,
    Child,
    Scheduler,
    Supervisor,
    batch_scheduling,
    binding_cpus,
    usable_cpus,
)
from zenswarm.lifecycle import ServiceError, join_timeout_s, raise_open_files_limit
from zenswarm.scenario import Scenario

if TYPE_CHECKING:
    from zenswarm.bus import Bus
    from zenswarm.commands.common import RunManifest

HELP = "run a scenario distributed: router, clock, recorder and one process per UAV"
EPILOG = """exit codes: 0 ok; 1 the run failed (a process died, ...); 2 bad input; 3 (--strict) the
realtime run was overloaded (achieved < 90 % of --rate, or > 5 % of decisions stale, or > 5 % of
UAV-ticks coasted: metrics.json "realtime"); 130 interrupted (SIGINT, Ctrl-C), 143 terminated
(SIGTERM)"""
EXIT_OVERLOADED = 3
OUTCOMES = {0: "ok", 1: "failed", EXIT_OVERLOADED: "overloaded", 130: "interrupted", 143: "terminated"}
"""manifest.json's `outcome` of a launch, by exit code."""
LARGE_RUN_UAVS = 500
"""A launch of more UAVs than this gets `LARGE_RUN_LEASE_S` unless --lease or ZENSWARM_LEASE says."""
LARGE_RUN_LEASE_S = 60.0
"""While a thousand sessions join one router on a small host, router and clients miss each other's
keep-alives for longer than zenoh's 10 s lease and close the links (measured: 1000 UAVs on 2 cores);
ROS 2's rmw_zenoh raises its lease to 60 s for the same reason."""
FINISH_TIMEOUT_S = 120.0
FINISH_PER_PAIR_SAMPLE_S = 1e-6
"""After the clock's Stop the recorder may take `FINISH_TIMEOUT_S` plus this per pair of UAVs and
sample to write the outputs: their metrics are over every pair of every sample (≈ 0.1 µs each
measured: 1000 UAVs for 2400 ticks take minutes; paper-4 adds nothing)."""


def finish_timeout_s(scenario: Scenario) -> float:
    """How long after the clock's Stop the recorder may take to write the outputs [s]."""
    n = len(scenario.uavs)
    return FINISH_TIMEOUT_S + FINISH_PER_PAIR_SAMPLE_S * (scenario.params.max_steps + 1) * n * (n - 1) / 2


POLL_S = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from zenswarm.commands.simulate import add_run_arguments

    parser.epilog = EPILOG
    parser.add_argument("scenario", type=Path, help="scenario TOML file (see scenarios/)")
    add_run_arguments(parser)
    parser.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep", help="clock mode")
    parser.add_argument(
        "--rate",
        type=float,
        help="realtime only (refused in lockstep): sim seconds per wall second (default: the clock's, 1)",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="realtime only: exit 3 when the run was overloaded (its figures are not the requested rate's)",
    )
    parser.add_argument(
        "--listen", metavar="ENDPOINT", help="router endpoint (default: a free loopback port)"
    )
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="use the router already running at ENDPOINT (none is started; needs --secrets or --insecure)",
    )
    parser.add_argument(
        "--secrets",
        type=Path,
        metavar="DIR",
        help="with --connect: the credentials folder that router was started with (zenswarm credentials)",
    )
    parser.add_argument(
        "--tls",
        type=Path,
        metavar="DIR",
        help="certificates folder (zenswarm certs): tls/ endpoints, mutual TLS, usrpwd inside",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="no authentication and no ACL: any process that reaches the router can forge messages",
    )
    parser.add_argument("--run-id", help="key namespace of the run (default: <scenario>-<random>)")
    parser.add_argument(
        "--cpu-binding",
        choices=get_args(Binding),
        default="auto",
        help="round-robin: bind each process started (router, recorder, clock, UAVs) to one CPU, in turn, "
        "of those the launcher may use (like `mpirun --bind-to core`; Linux); auto (default): round-robin "
        "when the processes outnumber those CPUs and their work is even (not --interest spatial), else none",
    )
    parser.add_argument(
        "--scheduler",
        choices=get_args(Scheduler),
        default="auto",
        help="batch: start every process under Linux's SCHED_BATCH (a throughput job: a woken thread "
        "does not preempt the running one); auto (default): batch in lockstep, normal in realtime "
        "(where a tick's latency counts)",
    )
    parser.add_argument(
        "--interest",
        choices=["all", "spatial"],
        default="all",
        help="all (default): every UAV hears every UAV; spatial: only the airspace cells within the"
        " communication range (needs --range or [comm] range; lockstep results stay equal)",
    )
    parser.add_argument(
        "--cell-size", type=float, metavar="M", help="--interest spatial: cell side (default: the range)"
    )
    parser.add_argument(
        "--cell-margin",
        type=float,
        metavar="M",
        help="--interest spatial: how far beyond the range a UAV subscribes, so that it re-subscribes"
        " only after flying this far (default: range / 10)",
    )
    parser.add_argument(
        "--lease",
        type=float,
        metavar="S",
        help="zenoh link lease of every process of the run: a link silent this long is closed (default:"
        f" ${{ZENSWARM_LEASE}}, else zenoh's 10 s, {LARGE_RUN_LEASE_S:g} s above {LARGE_RUN_UAVS} UAVs)",
    )
    parser.add_argument(
        "--per-process",
        type=int,
        default=1,
        metavar="K",
        help="host K UAV agents per OS process, each an asyncio agent of its own (default 1)",
    )
    parser.add_argument(
        "--session",
        choices=["per-agent", "per-process"],
        default="per-agent",
        help="per-agent (default): every UAV agent opens its own Zenoh session; per-process: the K"
        " agents of a process share one (the router then sends a state once per process, not per"
        " agent; each agent keeps its own cells, publishers and token, and the ACL lets"
        " the process put on its UAVs' keys only)",
    )
    from zenswarm.commands.common import add_comm_arguments

    add_comm_arguments(parser)
    from zenswarm.commands.live import add_port_arguments

    parser.add_argument(
        "--view",
        action="store_true",
        help="serve a live view of the run for a browser on this host (zenswarm view; needs zenswarm[view])",
    )
    add_port_arguments(parser)


def free_loopback_endpoint(tls: bool = False) -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"{'tls' if tls else 'tcp'}/127.0.0.1:{s.getsockname()[1]}"


def _apply_lease(lease_s: float | None, n_uavs: int) -> str | None:
    """Set `ZENSWARM_LEASE` for this process and those it starts (the flag; else the environment's;
    else `LARGE_RUN_LEASE_S` for a large run), or return why the flag or the environment is bad."""
    from zenswarm import broker_config
    from zenswarm.commands.common import number_problem

    problem = number_problem("--lease", lease_s, *broker_config.LEASE_RANGE_S)
    if problem is not None:
        return problem
    if lease_s is None:
        try:
            if broker_config.lease_ms() is not None:
                return None
        except ValueError as exc:
            return str(exc)
        if n_uavs <= LARGE_RUN_UAVS:
            return None
        lease_s = LARGE_RUN_LEASE_S
    os.environ[broker_config.LEASE_ENV] = f"{lease_s:g}"
    return None


def _connect_to(listen: str) -> str:
    """Where the clients connect to reach a router listening on `listen` (a wildcard address
    becomes loopback)."""
    host, port = _host_port(listen)
    return f"{listen.split('/', 1)[0]}/{host if ':' not in host else f'[{host}]'}:{port}"


_ENDPOINT = re.compile(r"(tcp|tls)/(\[[0-9A-Fa-f:.]{2,45}\]|[A-Za-z0-9.-]{1,253}):([0-9]{1,5})")


def endpoint_problem(endpoint: str, tls: bool = False) -> str | None:
    """Why `endpoint` is not a `tcp/HOST:PORT` endpoint (`tls/` with `tls`; HOST a name, an IPv4
    or a [IPv6] address; PORT in 1..65535), or None."""
    m = _ENDPOINT.fullmatch(endpoint)
    shown = endpoint if len(endpoint) <= 60 else endpoint[:60] + "…"
    proto = "tls" if tls else "tcp"
    if m is None or m.group(1) != proto:
        return f"expected {proto}/HOST:PORT (e.g. {proto}/127.0.0.1:7447), got {shown!r}"
    if not 1 <= int(m.group(3)) <= 65535:
        return f"port {m.group(3)} is not in 1..65535"
    return None


def _host_port(endpoint: str) -> tuple[str, int]:
    m = re.fullmatch(r"(?:tcp|tls)/\[?([^\]]+?)\]?:(\d+)", endpoint.split("#")[0].split("?")[0])
    if m is None:
        raise ValueError(f"not a tcp endpoint: {endpoint!r}")
    host = m.group(1)
    return ("127.0.0.1" if host in ("0.0.0.0", "::") else host), int(m.group(2))


def _scale_problem(args: argparse.Namespace, scenario: Scenario) -> str | None:
    """What is wrong with --interest, --cell-size, --cell-margin and --per-process, or None."""
    if args.per_process < 1:
        return f"--per-process: must be at least 1, got {args.per_process}"
    if args.session == "per-process" and args.connect and not args.insecure:
        return (
            "--session per-process with --connect needs --insecure: the ACL of a `zenswarm credentials`"
            " folder lets each UAV's own user, not its process's, put on its keys"
        )
    if args.interest == "all":
        if args.cell_size is not None or args.cell_margin is not None:
            return "--cell-size and --cell-margin apply to --interest spatial only"
        return None
    from zenswarm.cells import interest_for
    from zenswarm.messages import Roster

    roster = Roster.of(scenario)
    try:
        interest_for(scenario.comm.range, roster.v_bound, roster.dt, args.cell_size, args.cell_margin)
    except ValueError as exc:
        return f"--interest spatial: {exc}"
    return None


def _auth_problem(args: argparse.Namespace) -> str | None:
    """Why the security flags do not fit together, or None."""
    if args.insecure and (args.secrets or args.tls):
        return "--insecure turns authentication off: give no --secrets or --tls with it"
    if args.secrets is not None and not args.connect:
        return "--secrets is for --connect (a launch that starts its router makes its own)"
    if args.connect and not args.insecure and args.secrets is None:
        return "--connect needs --secrets DIR (from zenswarm credentials, as its router) or --insecure"
    for flag, folder in (("--secrets", args.secrets), ("--tls", args.tls)):
        if folder is not None and not folder.is_dir():
            return f"{flag} {folder}: not a folder"
    return None


@dataclass(frozen=True)
class Security:
    """How this launch's processes authenticate: `secrets` None is --insecure."""

    secrets: Secrets | None
    tls: Path | None
    generated: bool  # the folder is this run's own (removed at the end)

    def child_args(self, principal: str) -> list[str]:
        """The flags that hand a child its own credentials file only."""
        if self.secrets is None:
            return []
        out = ["--credentials", str(self.secrets.credentials[principal])]
        return out + (["--tls", str(self.tls)] if self.tls is not None else [])

    def group_args(self, principals: list[str]) -> list[str]:
        """`child_args` of a process hosting several UAVs: one credentials file per id, in order."""
        if self.secrets is None or len(principals) == 1:
            return self.child_args(principals[0])
        out = ["--credentials", ",".join(str(self.secrets.credentials[p]) for p in principals)]
        return out + (["--tls", str(self.tls)] if self.tls is not None else [])

    def auth(self, principal: str) -> Auth | None:
        if self.secrets is None:
            return None
        creds = load_credentials(self.secrets.credentials[principal])
        return Auth(creds, None if self.tls is None else tls_files(self.tls, creds.user))


def _security(args: argparse.Namespace, scenario: Scenario, run_id: str, out: Path) -> Security:
    """Write this run's secrets (or find those of --secrets); raises AccessError or OSError."""
    tls = args.tls.resolve() if args.tls is not None else None
    if args.insecure:
        return Security(None, None, False)
    if args.secrets is not None:
        folder = args.secrets
        users = principals(scenario.ids)
        creds = {u: folder / f"{u}.json" for u in users}
        missing = [p.name for p in creds.values() if not p.is_file()]
        if missing:
            raise AccessError(f"--secrets {folder}: no {missing[0]} (made for another scenario?)")
        for path in creds.values():
            load_credentials(path)
        return Security(Secrets(folder, folder / ROUTER_CONFIG, creds), tls, False)
    sessions = _groups(scenario, args.per_process) if args.session == "per-process" else []
    secrets = write_secrets(out / "secrets", run_id, scenario, tls_dir=tls, sessions=sessions)
    return Security(secrets, tls, True)


def _groups(scenario: Scenario, k: int) -> list[list[str]]:
    """The UAV ids of each UAV process, in scenario order, `k` to a process (`--per-process`)."""
    return [[u.id for u in scenario.uavs[n : n + k]] for n in range(0, len(scenario.uavs), k)]


class LaunchFailed(RuntimeError):
    """A part of the run failed; the message names it."""


@dataclass
class Progress:
    tick: int = 0
    t: float = 0.0
    min_inter: float | None = None
    stop_reason: str | None = None
    started_at: float | None = None
    stop_at: float | None = None
    recorder_stopped: str = ""  # why the recorder stopped recording, as it said on the bus


def run(args: argparse.Namespace) -> int:
    from zenswarm.bounds import MAX_RATE, name_problem
    from zenswarm.commands.common import (
        bad_input,
        claim_out,
        load_run_or_report,
        number_problem,
        scenario_manifest,
    )

    scenario = load_run_or_report(args)
    if scenario is None:
        return 2
    raise_open_files_limit()  # (inherited by the router and the UAV processes)
    if args.rate is not None and args.mode != "realtime":
        return bad_input(
            "--rate applies to --mode realtime only (a lockstep clock ticks as fast as the UAVs go)"
        )
    if args.strict and args.mode != "realtime":
        return bad_input("--strict applies to --mode realtime only")
    problem = number_problem("--rate", args.rate, 0.0, MAX_RATE, open_lo=True)
    if problem is not None:
        return bad_input(problem)
    if args.listen and args.connect:
        return bad_input("give --listen or --connect, not both")
    for flag, endpoint in (("--listen", args.listen), ("--connect", args.connect)):
        if endpoint is not None:
            problem = endpoint_problem(endpoint, tls=args.tls is not None)
            if problem is not None:
                return bad_input(f"{flag}: {problem}")
    problem = _auth_problem(args)
    if problem is not None:
        return bad_input(problem)
    if args.view:
        from zenswarm.commands.live import view_problem

        problem = view_problem(args)
        if problem is not None:
            return bad_input(problem)
    problem = _scale_problem(args, scenario)
    if problem is not None:
        return bad_input(problem)
    problem = _apply_lease(args.lease, len(scenario.uavs))
    if problem is not None:
        return bad_input(problem)
    if args.cpu_binding == "round-robin" and not usable_cpus():
        return bad_input("--cpu-binding round-robin needs Linux (sched_setaffinity)")
    from zenswarm import keys

    slug = re.sub(r"[^A-Za-z0-9_-]+", "-", scenario.name).strip("-")[:57] or "run"
    run_id = args.run_id or f"{slug}-{secrets.token_hex(3)}"
    problem = name_problem(run_id)
    if problem is not None:
        return bad_input(f"--run-id: {problem}")
    try:
        keys.check_chunk(run_id, "run id")
        for u in scenario.uavs:
            keys.state(run_id, u.swarm, u.id)
    except keys.KeyChunkError as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return 2
    out = claim_out(args.out, Path("runs") / scenario.name, force=args.force)
    if out is None:
        return 2
    try:
        security = _security(args, scenario, run_id, out)
    except AccessError as exc:
        return bad_input(str(exc))
    except OSError as exc:
        return bad_input(f"{out / 'secrets'}: cannot write the run's credentials ({exc.strerror})")
    if args.insecure:
        print(f"zenswarm: {INSECURE_WARNING}", file=sys.stderr, flush=True)
    warning = None if args.listen is None else exposure_warning(args.listen)
    if warning is not None:
        print(f"zenswarm: {warning}", file=sys.stderr, flush=True)
    if args.connect:  # (a router we start has no member of any run)
        refused = asyncio.run(_refuse_live_run(args.connect, run_id, security.auth("launcher")))
        if refused is not None:
            print(f"zenswarm: error: {refused}", file=sys.stderr)
            if security.generated and security.secrets is not None:
                remove_secrets(security.secrets.folder)
            return refused.exit_code
    manifest = scenario_manifest(args, out, scenario, runtime=f"zenoh-{args.mode}", run_id=run_id)
    outcome = "interrupted"
    try:
        code = asyncio.run(_launch(args, scenario, run_id, out, security, manifest))
        outcome = OUTCOMES.get(code, f"exit {code}")
        return code
    finally:
        manifest.finish(outcome)
        if security.generated and security.secrets is not None:
            remove_secrets(security.secrets.folder)


async def _refuse_live_run(endpoint: str, run_id: str, auth: Auth | None) -> ServiceError | None:
    """Why run `run_id` cannot start on the router at `endpoint`: it has live members
    (`RunIdTaken`, exit 2), no router answers there (`ConnectError`, exit 2) or it refused the session
    (`AuthError`, exit 2); None if it can.
    Runs before any child starts, and its session is closed by then."""
    from zenswarm.bus import Bus, BusError
    from zenswarm.lifecycle import RunIdTaken

    try:
        async with Bus(endpoint, auth=auth) as bus:
            await bus.refuse_live_run(run_id)
    except (RunIdTaken, BusError) as exc:
        return exc
    return None


async def _launch(
    args: argparse.Namespace,
    scenario: Scenario,
    run_id: str,
    out: Path,
    security: Security,
    manifest: RunManifest,
) -> int:
    n_uav_processes = -(-len(scenario.uavs) // args.per_process)
    from zenswarm import compiled

    if compiled.agent_path(scenario.params, n_uav_processes, len(scenario.uavs)) == "compiled":
        # (once here, so that the UAV processes find the kernel in numba's cache, not compile it
        # each at the same time: on a loaded machine that can outlast the clock's join timeout)
        compiled.warm(scenario.params)
    # UAV processes, clock, recorder (, router, view)
    n_processes = n_uav_processes + 2 + int(not args.connect) + int(args.view)
    uneven = args.interest == "spatial"
    sup = Supervisor(out, cpus=binding_cpus(args.cpu_binding, n_processes, uneven=uneven))
    batch = args.scheduler == "batch" or (args.scheduler == "auto" and args.mode == "lockstep")
    batch = batch and batch_scheduling()  # (before the first child: they all inherit it)
    manifest.extra["scheduler"] = "batch" if batch else "normal"
    interrupted: list[signal.Signals] = []
    loop = asyncio.get_running_loop()
    main = asyncio.current_task()
    assert main is not None

    def on_signal(sig: signal.Signals) -> None:
        if not interrupted:
            interrupted.append(sig)
            main.cancel()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal, sig)
    progress = Progress()
    started = time.monotonic()
    n = len(scenario.uavs)
    from zenswarm.commands.common import comm_summary

    print(
        f"launch {scenario.name}: {n} UAVs in {n_uav_processes} processes, {args.mode}, interest"
        f" {args.interest}, run id {run_id}, output {out}/; "
        f"{comm_summary(scenario)}, seed {scenario.comm_seed}"
        + (f"; processes bound to CPUs {','.join(map(str, sup.cpus))} round-robin" if sup.cpus else "")
        + ("; scheduler batch" if batch else "")
        + (f"; zenoh lease {lease} s" if (lease := os.environ.get(LEASE_ENV)) else ""),
        flush=True,
    )
    try:
        await _supervise(args, scenario, run_id, out, sup, progress, security)
    except asyncio.CancelledError:
        sup.stop_all()
        _salvage(out, args)
        when = f"at tick {progress.tick}" if progress.started_at is not None else "while starting"
        print(
            f"zenswarm: interrupted ({interrupted[0].name if interrupted else 'cancelled'}) {when}; "
            f"all {len(sup.children)} processes stopped; recorded data kept in {out}/",
            file=sys.stderr,
        )
        return 128 + (interrupted[0] if interrupted else signal.SIGINT)
    except LaunchFailed as exc:
        sup.stop_all()
        _salvage(out, args)
        print(f"zenswarm: error: {exc}; recorded data kept in {out}/", file=sys.stderr)
        manifest.extra["error"] = str(exc)
        return 1
    finally:
        sup.stop_all()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    from zenswarm.analysis.outputs import METRICS_FILE, realtime_warning, summary_line

    metrics = _read_json(out / METRICS_FILE)
    ticks_s = ""
    if (
        progress.started_at is not None
        and progress.stop_at is not None
        and progress.stop_at > progress.started_at
    ):
        rate = progress.tick / (progress.stop_at - progress.started_at)
        ticks_s = f", {rate:.{0 if rate >= 10 else 2}f} ticks/s"
    live = "" if progress.min_inter is None else f"; live min inter-swarm {progress.min_inter:.3f} m"
    print(summary_line(metrics))
    print(
        f"run {run_id}: {progress.tick} ticks ({progress.stop_reason})"
        f" in {time.monotonic() - started:.1f} s{ticks_s}{live}"
    )
    print(f"wrote {out}/")
    _warn_recording(metrics)
    warning = realtime_warning(metrics)
    if warning is not None:
        print(f"zenswarm: {warning}", file=sys.stderr)
        if args.strict:
            return EXIT_OVERLOADED
    return 0


def _warn_recording(metrics: dict[str, object]) -> None:
    from zenswarm.analysis.recorder import recording_warning

    warning = recording_warning(metrics)
    if warning is not None:
        print(f"zenswarm: {warning}", file=sys.stderr)


def _read_json(path: Path) -> dict[str, object]:
    import json

    data: dict[str, object] = json.loads(path.read_text())
    return data


def _salvage(out: Path, args: argparse.Namespace) -> None:
    """Write the outputs of what was recorded (a crashed or interrupted run)."""
    from zenswarm.analysis.recorder import LOG_FILE, finalize

    if not (out / LOG_FILE).is_file():
        return
    try:
        _warn_recording(finalize(out, plots=not args.no_plots))
    except (ValueError, OSError) as exc:
        print(f"zenswarm: note: could not rebuild outputs from the recording: {exc}", file=sys.stderr)


async def _supervise(
    args: argparse.Namespace,
    scenario: Scenario,
    run_id: str,
    out: Path,
    sup: Supervisor,
    progress: Progress,
    security: Security,
) -> None:
    import msgspec

    common = ["--scenario", str(args.scenario), "--run-id", run_id]
    if args.params is not None:
        common += ["--params", str(args.params)]
    # every UAV (and the recorder, for metrics.json) gets the effective link conditions and seed
    comm = ["--comm", msgspec.json.encode(scenario.comm).decode(), "--seed", str(scenario.comm_seed)]
    if args.connect:
        endpoint = args.connect
    else:
        endpoint = args.listen or free_loopback_endpoint(tls=args.tls is not None)
        secrets = security.secrets
        auth = ["--insecure"] if secrets is None else ["--auth", str(secrets.router_config)]
        router = sup.start(
            "router", "router", "zenswarm.router", ["--listen", endpoint, *auth, "--watch-parent"]
        )
        await _wait_router(endpoint, router)
        endpoint = _connect_to(endpoint)
    joined = [*common, "--connect", endpoint, "--watch-parent"]
    rec_args = [*joined, *comm, "--out", str(out), "--mode", args.mode] + (
        ["--no-plots"] if args.no_plots else []
    )
    rec_args += security.child_args("recorder")
    sup.start("recorder", "recorder", "zenswarm.analysis", ["record", *rec_args])
    if args.view:
        from zenswarm.commands.live import start_view

        start_view(sup, args, endpoint, run_id, security.child_args("observer") or ["--insecure"])
    rate = [] if args.rate is None else ["--rate", str(args.rate)]
    clock_args = [*joined, "--mode", args.mode, *rate, "--wait-for", "recorder/recorder"]
    clock_args += security.child_args("clock")
    clock = sup.start("clock", "clock", "zenswarm.sim_clock", clock_args)
    interest = [] if args.interest == "all" else ["--interest", "spatial"]
    interest += [] if args.cell_size is None else ["--cell-size", str(args.cell_size)]
    interest += [] if args.cell_margin is None else ["--cell-margin", str(args.cell_margin)]
    uavs: dict[str, Child] = {}
    k = args.per_process
    for group in _groups(scenario, k):
        await asyncio.sleep(0)  # a signal's handler runs here: stop spawning at once
        if args.session == "per-process":
            auth = ["--session", "per-process", *security.child_args(group[0])]
        else:
            auth = security.group_args(group)
        uav_args = [*joined, *comm, *interest, "--uav-id", ",".join(group), *auth]
        name = f"uav-{group[0]}" if len(group) == 1 else f"uavs-{group[0]}-{group[-1]}"
        child = sup.start("uav", name, "zenswarm.agents", uav_args)
        uavs.update(dict.fromkeys(group, child))
    print(f"router {endpoint}; pids in {out / 'pids.json'}", flush=True)

    # only now (every child exec'd) open our own session: never fork after zenoh.open
    from zenswarm import keys
    from zenswarm.bus import Bus, BusError
    from zenswarm.messages import Inbox, Lost, Metrics, Roster, Start, Stop
    from zenswarm.progress import Progress as Bar

    inbox = Inbox(run_id, Roster.of(scenario))
    total = scenario.params.max_steps
    try:
        async with Bus(endpoint, auth=security.auth("launcher")) as bus:
            # no per-tick traffic: control (start, stop, losses) and the recorder's 4 Hz metrics
            subs = [bus.subscribe(k) for k in (keys.all_control(run_id), keys.all_metrics(run_id))]
            alive = bus.watch_liveliness(keys.all_alive(run_id, "uav"))
            present: set[str] = set()
            lost: dict[str, int] = {}
            started = False
            join_deadline = time.monotonic() + join_timeout_s(len(uavs))
            finish_deadline: float | None = None
            with Bar(total, label="launch", unit="ticks") as bar:
                while True:
                    for ev in alive.pending():
                        if (uav_id := ev.key.rsplit("/", 1)[-1]) in uavs:  # (not any token's id)
                            (present.add if ev.alive else present.discard)(uav_id)
                    for sample in [s for sub in subs for s in sub.pending()]:
                        msg = inbox.accept(sample.key, sample.payload)
                        match msg:
                            case Metrics():
                                progress.min_inter = msg.min_inter_swarm_m
                                progress.recorder_stopped = msg.stopped or progress.recorder_stopped
                                if msg.tick > progress.tick:
                                    progress.tick, progress.t = msg.tick, msg.t
                            case Start():
                                started = True
                                progress.started_at = time.monotonic()
                            case Stop():
                                progress.tick, progress.t = msg.tick, msg.t
                                progress.stop_reason = msg.reason
                                progress.stop_at = time.monotonic()
                                bar.finish(msg.tick)  # (every swarm may have arrived before t_max)
                                bar.phase("writing outputs (recorder)")
                            case Lost():
                                lost.setdefault(msg.uav_id, msg.tick)
                            case _:
                                pass
                    if not started:
                        bar.describe(f"{len(present)}/{len(uavs)} UAVs joined")
                    elif progress.stop_at is None:
                        d = "-" if progress.min_inter is None else f"{progress.min_inter:.2f} m"
                        bar.describe(f"t={progress.t:.1f} s, min inter-swarm {d}")
                        bar.moved_to(progress.tick)

                    failed = [c for c in sup.poll() if c.exit_code != 0]
                    if failed or lost:
                        raise _failure(sup, bus, progress, failed, lost, uavs)
                    if not started and time.monotonic() > join_deadline:
                        missing = sorted(set(uavs) - present)
                        raise LaunchFailed(
                            f"UAVs not joined after {join_timeout_s(len(uavs)):.0f} s: {', '.join(missing)}"
                        )
                    if clock.exit_code is not None and finish_deadline is None:
                        finish_deadline = time.monotonic() + finish_timeout_s(scenario)
                    if not sup.running("recorder") and not sup.running("clock") and not sup.running("uav"):
                        return
                    if finish_deadline is not None and time.monotonic() > finish_deadline:
                        late = ", ".join(c.name for c in sup.running() if c.role != "router")
                        raise LaunchFailed(
                            f"still running {finish_timeout_s(scenario):.0f} s after the clock stopped:"
                            f" {late}"
                        )
                    await asyncio.sleep(POLL_S)
    except BusError as exc:
        raise LaunchFailed(f"launcher: {exc}") from None


def _failure(
    sup: Supervisor,
    bus: Bus,
    progress: Progress,
    failed: list[Child],
    lost: dict[str, int],
    uavs: dict[str, Child],
) -> LaunchFailed:
    """What failed, root cause first: the router (gone, stopped or unreachable: every other part
    fails because of it), then a stopped part, then the first part that exited, then a lost UAV."""
    where = f" at tick {progress.tick}"
    routers = [c for c in sup.children if c.role == "router"]
    for router in routers:
        if router.exit_code is not None:
            return LaunchFailed(f"router (pid {router.pid}) {router.describe_exit()}{where}{_why(router)}")
        if router.stopped():
            return LaunchFailed(f"router (pid {router.pid}) is stopped (SIGSTOP){where}")
    if not bus.connected():
        router_ = f"router (pid {routers[0].pid})" if routers else f"router at {bus.connect}"
        return LaunchFailed(f"{router_} is not answering (the launcher lost its session){where}")
    for child in sup.running():
        if child.stopped():
            return LaunchFailed(f"{_named(child, uavs)} (pid {child.pid}) is stopped (SIGSTOP){where}")
    if failed:
        child = failed[0]
        said = progress.recorder_stopped if child.role == "recorder" else ""  # its log may be on a full disk
        why = f": {said}" if said else _why(child)
        return LaunchFailed(f"{_named(child, uavs)} (pid {child.pid}) {child.describe_exit()}{where}{why}")
    uav_id, tick = min(lost.items(), key=lambda item: item[1])
    pid = f" (pid {uavs[uav_id].pid})" if uav_id in uavs else ""
    return LaunchFailed(f"UAV {uav_id}{pid} lost at tick {tick} (its liveliness token is gone)")


def _named(child: Child, uavs: dict[str, Child] | None = None) -> str:
    hosted = [u for u, c in (uavs or {}).items() if c is child]
    if len(hosted) > 1:  # (--per-process: the process took all of them with it)
        return f"the process of UAVs {', '.join(hosted)}"
    return f"UAV {child.name.removeprefix('uav-')}" if child.role == "uav" else child.name


def _why(child: Child) -> str:
    if child.exit_code is not None and child.exit_code < 0:
        return ""
    line = child.last_error()
    return f": {line}" if line else ""


async def _wait_router(endpoint: str, router: Child) -> None:
    """Wait (bounded) until the router accepts TCP connections."""
    host, port = _host_port(endpoint)
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        if router.proc.poll() is not None:
            router.exit_code = router.proc.returncode
            raise LaunchFailed(f"router (pid {router.pid}) {router.describe_exit()}{_why(router)}")
        try:
            _reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), 1.0)
        except (OSError, TimeoutError):
            await asyncio.sleep(0.05)
            continue
        writer.close()
        await writer.wait_closed()
        return
    raise LaunchFailed(f"router on {endpoint} not accepting connections after 15 s")
