"""Lockstep throughput of the distributed runtime versus a raw floor, for N = 9, 30, 50, 100.

full:  `zenswarm launch` (router, recorder, clock, N UAV agents running the model, packed at least
       five to a process and into at most about ten processes, `--per-process max(5, ceil(N / 10))`;
       `--per-process 1` measures one process per UAV);
shared: `full` with `--session per-process`: the agents of a process share one Zenoh session, so
       the router sends each state once per process, not once per agent (not the floor's topology:
       reported beside the ratio, not in it);
floor: the same router and clock with N processes that answer every tick with a same-size
       `UavState` (no model, no recorder), on the same asyncio `Bus` as the UAVs;
raw:   the same router, but a synchronous clock and N synchronous agents on plain zenoh FIFO
       `recv()` loops (no asyncio, no decoding): what the transport alone allows. The `floor` is
       the reference of the ratio; `raw` shows what our asyncio shell itself costs.

Both rates come from the clock (ticks / wall time from Start to Stop). RSS per UAV process is read
from /proc mid-run. Prints a table and writes benchmarks/results/lockstep.json. Not a test.

The UAV processes of `full` fly the step a long run flies (`--engine long-run`, the default): the
compiled one where a run has at most `COMPILED_AGENT_PROCESSES` UAV processes. The benchmark's
runs are shorter than `COMPILED_AGENT_MIN_STEPS`, so a launch of the same length would fly NumPy
to save numba's start-up (≈ 1.1 CPU s a process, before Start: not in the rate either way);
`--engine as-launched` measures that.

    python benchmarks/lockstep.py [--sizes 9 30 50 100] [--ticks-budget 6000] [--repeat 3]
        [--per-process auto|K] [--engine long-run|as-launched] [--scheduler batch|normal]

All three runs' processes share one scheduling policy (`--scheduler`, default batch: what a
lockstep `zenswarm launch` uses), so the ratio compares the shell, not the policies.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, get_args

if TYPE_CHECKING:
    from collections.abc import Callable

    import zenoh

    from zenswarm.launch.supervisor import Binding

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))


ROUTER = [sys.executable, "-m", "zenswarm.router", "--insecure"]
"""The floors' router: no auth (their bare sessions carry no credentials; `full` has them)."""


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def scenario_toml(n: int, ticks: int) -> str:
    """N UAVs in swarms of up to 10, swarms 3 km apart (no inter-swarm interaction), flying +x."""
    lines = [f'name = "bench-{n}"', "dt = 0.1", f"t_max = {ticks * 0.1:.1f}", "d0 = 15.0", ""]
    for s in range((n + 9) // 10):
        y = 3000.0 * s
        lines += [
            "[[swarm]]",
            f'label = "S{s}"',
            'uav_type = "fixed_wing"',
            f"target = [5000.0, {y}, 0.0]",
            "",
        ]
        for m in range(min(10, n - 10 * s)):
            lines += [
                "[[swarm.uav]]",
                f'id = "uav{10 * s + m + 1}"',
                f"position = [{30.0 * (m % 5)}, {y + 30.0 * (m // 5)}, 0.0]",
                "velocity = [5.0, 0.0, 0.0]",
                "",
            ]
    return "\n".join(lines)


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def clock_rate(log: Path) -> float:
    m = re.search(r"(\d+(?:\.\d+)?) ticks/s", log.read_text())
    return float(m.group(1)) if m else float("nan")


def sample_rss(pids: list[int], proc: subprocess.Popen[bytes], clock_log: Path) -> list[float]:
    """RSS of the UAV processes once the run is under way (polled condition: clock has started)."""
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.5)
        values = [r for r in (rss_mb(p) for p in pids) if r is not None]
        if len(values) == len(pids) and values:
            return values
    return []


def binder(binding: Binding, n_uavs: int) -> Callable[[subprocess.Popen[bytes]], subprocess.Popen[bytes]]:
    """Binds each process it is given to the next CPU, as `zenswarm launch --cpu-binding` binds the
    N + 3 processes of a launch of N UAVs, so that the three runs of a size are bound alike."""
    from zenswarm.launch.supervisor import RoundRobin, binding_cpus

    bind = RoundRobin(binding_cpus(binding, n_uavs + 3))

    def bound(proc: subprocess.Popen[bytes]) -> subprocess.Popen[bytes]:
        bind(proc.pid)
        return proc

    return bound


PACKED_AT_LEAST = 5
"""`--per-process auto` packs at least this many UAV agents into a process: a process costs each
tick its own wake-ups (zenoh's receive, callback and send threads, the event loop) whatever it
hosts, so on a small host a few full processes beat many near-empty ones (N = 9 on 2 cores, in
ticks/s: K = 1 134-168, K = 3 201-238, K = 5 255-307, K = 9 208-234, benchmarks/README.md)."""


def per_process(n: int, wanted: str) -> int:
    """UAV agents per process of `full`: `wanted`, or for "auto" max(5, ceil(n / 10)) (at most about
    ten processes: from N = 50 on, more agents in a process make its one thread the bottleneck)."""
    return min(n, max(PACKED_AT_LEAST, -(-n // 10))) if wanted == "auto" else int(wanted)


def full_env(n: int, k: int, engine: str) -> dict[str, str]:
    """The environment of `full`: for "long-run", the compiled step wherever a long run flies it."""
    from zenswarm.compiled import COMPILED_AGENT_PROCESSES, ENV

    e = env()
    if engine == "long-run" and ENV not in os.environ and -(-n // k) <= COMPILED_AGENT_PROCESSES:
        e[ENV] = "compiled"
    return e


def run_full(
    scn: Path,
    out: Path,
    n: int,
    binding: Binding,
    k: int = 1,
    engine: str = "long-run",
    scheduler: str = "batch",
    session: str = "per-agent",
) -> dict[str, float]:
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scn), "--out", str(out), "--no-plots"]
    cmd += ["--cpu-binding", binding, "--per-process", str(k), "--scheduler", scheduler, "--session", session]
    proc = subprocess.Popen(
        cmd, env=full_env(n, k, engine), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    pids_file = out / "pids.json"
    n_processes = -(-n // k)
    while proc.poll() is None and not (
        pids_file.exists() and len(json.loads(pids_file.read_text())) >= n_processes + 4
    ):
        time.sleep(0.2)
    pids = json.loads(pids_file.read_text())
    uav_pids = [v for name, v in pids.items() if name.startswith(("uav-", "uavs-"))]
    time.sleep(3.0)  # let the processes import and join before sampling memory
    rss = sample_rss(uav_pids, proc, out / "logs" / "clock.log")
    proc.wait(600)
    return {
        "ticks_per_s": clock_rate(out / "logs" / "clock.log"),
        "rss_mb_per_uav": sum(rss) / n if rss else float("nan"),  # (K UAVs share a process's)
    }


def run_floor(scn: Path, out: Path, ids: list[str], binding: Binding) -> dict[str, float]:
    from zenswarm.commands.launch import free_loopback_endpoint

    out.mkdir(parents=True, exist_ok=True)
    ep = free_loopback_endpoint()
    run_id = f"floor-{len(ids)}"
    bind = binder(binding, len(ids))
    procs = [bind(subprocess.Popen([*ROUTER, "--listen", ep], env=env()))]
    wait_for_router(ep, procs[0])
    clock_log = out / "clock.log"
    clock_cmd = [
        sys.executable,
        "-m",
        "zenswarm.sim_clock",
        "--scenario",
        str(scn),
        "--run-id",
        run_id,
        "--connect",
        ep,
    ]
    with open(clock_log, "wb") as log:
        clock = bind(subprocess.Popen(clock_cmd, env=env(), stderr=log))
        agents = [
            bind(subprocess.Popen([sys.executable, __file__, "floor-agent", ep, run_id, u], env=env()))
            for u in ids
        ]
        time.sleep(3.0)
        rss = [r for r in (rss_mb(a.pid) for a in agents) if r is not None]
        clock.wait(600)
    for a in agents:
        a.terminate()
    for a in agents:
        a.wait(30)
    procs[0].terminate()
    procs[0].wait(30)
    return {"ticks_per_s": clock_rate(clock_log), "rss_mb_per_uav": sum(rss) / max(1, len(rss))}


def wait_for_router(ep: str, router: subprocess.Popen[bytes]) -> None:
    """Until the router started for `ep` (tcp/127.0.0.1:port) accepts connections (polled: a
    loaded machine starts it in seconds, and an agent that finds no router exits)."""
    import socket

    port = int(ep.rsplit(":", 1)[1])
    deadline = time.monotonic() + 120
    while router.poll() is None and time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            time.sleep(0.5)  # (zenoh's listener is up; let the router finish starting)
            return
        except OSError:
            time.sleep(0.2)
    raise RuntimeError(f"no router at {ep}")


def bench_swarm(uav_id: str) -> str:
    """The swarm label `scenario_toml` gives `uav_id` (swarms of 10: uav1-10 in S0, ...)."""
    return f"S{(int(uav_id[3:]) - 1) // 10}"


def bench_state(run_id: str, uav_id: str, seq: int, tick: int) -> bytes:
    """A UAV's encoded `UavState` of the size the full system sends (no model): at its start
    position of `scenario_toml`, with its goal there, so that the clock's roster check accepts it."""
    from zenswarm.messages import SCHEMA_VERSION, UavState, encode

    m, s = (int(uav_id[3:]) - 1) % 10, (int(uav_id[3:]) - 1) // 10
    return encode(
        UavState(
            v=SCHEMA_VERSION,
            run_id=run_id,
            sender=uav_id,
            seq=seq,
            tick=tick,
            t=tick * 0.1,
            swarm=bench_swarm(uav_id),
            uav_type="fixed_wing",
            pos=(30.0 * (m % 5) + 0.1, 3000.0 * s + 30.0 * (m // 5) + 0.1, 0.1),
            vel=(5.1, 0.1, 0.1),
            goal=(5000.0, 3000.0 * s, 0.0),
        )
    )


async def floor_agent(ep: str, run_id: str, uav_id: str) -> None:
    """Answer each tick with a same-size UavState; no model."""
    from zenswarm import keys
    from zenswarm.bus import Bus
    from zenswarm.messages import Inbox, Start, Stop, Tick

    inbox = Inbox(run_id)
    swarm = bench_swarm(uav_id)
    key = keys.state(run_id, swarm, uav_id)
    seq = 0

    def state(tick: int) -> bytes:
        nonlocal seq
        seq += 1
        return bench_state(run_id, uav_id, seq - 1, tick)

    async with Bus(ep) as bus:
        # subscribed exactly like a UAV: peer states queue, the tick wakes the loop
        sub = bus.subscribe(
            f"{keys.run_root(run_id)}/**", remote_only=True, wake_on=keys.wake_prefixes(run_id)
        )
        bus.declare_token(keys.alive(run_id, "uav", uav_id))
        while True:
            for sample in await sub.batch(600.0):
                msg = inbox.accept(sample.key, sample.payload)
                if isinstance(msg, Start):
                    bus.publish(key, state(0))
                elif isinstance(msg, Tick):
                    bus.publish(key, state(msg.tick))
                elif isinstance(msg, Stop):
                    return


def run_raw(scn: Path, out: Path, ids: list[str], binding: Binding) -> dict[str, float]:
    """Router + `raw-clock` + N `raw-agent` processes (sync zenoh, no asyncio)."""
    from zenswarm.commands.launch import free_loopback_endpoint
    from zenswarm.scenario import load_scenario

    out.mkdir(parents=True, exist_ok=True)
    ep = free_loopback_endpoint()
    run_id = f"raw-{len(ids)}"
    params = load_scenario(scn).params
    ticks = params.max_steps
    bind = binder(binding, len(ids))
    router = bind(subprocess.Popen([*ROUTER, "--listen", ep], env=env()))
    wait_for_router(ep, router)
    log = out / "clock.log"
    with open(log, "wb") as fh:
        me = [sys.executable, __file__]
        clock = bind(
            subprocess.Popen([*me, "raw-clock", ep, run_id, str(len(ids)), str(ticks)], env=env(), stderr=fh)
        )
        agents = [bind(subprocess.Popen([*me, "raw-agent", ep, run_id, u], env=env())) for u in ids]
        clock.wait(600)
    for a in agents:
        a.wait(30)
    router.terminate()
    router.wait(30)
    return {"ticks_per_s": clock_rate(log)}


def _raw_session(ep: str) -> zenoh.Session:
    import zenoh

    from zenswarm.bus import _config

    return zenoh.open(_config("client.json5", connect=ep))


def raw_clock(ep: str, run_id: str, n: int, ticks: int) -> None:
    """Publish tick k, wait for N state samples, repeat; print the rate (sync zenoh)."""
    import zenoh

    from zenswarm import keys
    from zenswarm.messages import SCHEMA_VERSION, Tick, encode

    session = _raw_session(ep)
    try:
        states = session.declare_subscriber(keys.all_states(run_id), zenoh.handlers.FifoChannel(1 << 16))
        tick_pub = session.declare_publisher(
            keys.tick(run_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        while len(list(session.liveliness().get(keys.all_alive(run_id, "uav")))) < n:
            time.sleep(0.2)

        def tick(k: int) -> bytes:
            msg = Tick(
                v=SCHEMA_VERSION,
                run_id=run_id,
                sender="clock",
                seq=k,
                tick=k,
                t=k * 0.1,
                mode="lockstep",
                n_states=n,
            )
            return encode(msg)

        t0 = time.monotonic()
        for k in range(1, ticks + 1):
            tick_pub.put(tick(k))
            for _ in range(n):
                states.recv()
        wall = time.monotonic() - t0
        tick_pub.put(b"stop")
        time.sleep(0.5)
        print(f"raw clock: {ticks} ticks in {wall:.1f} s wall, {ticks / wall:.1f} ticks/s", file=sys.stderr)
    finally:
        session.close()


def raw_agent(ep: str, run_id: str, uav_id: str) -> None:
    """Answer each tick with a same-size `UavState`; peer states are received, not decoded."""
    import zenoh

    from zenswarm import keys

    swarm = bench_swarm(uav_id)
    session = _raw_session(ep)
    try:
        sub = session.declare_subscriber(
            f"{keys.run_root(run_id)}/**",
            zenoh.handlers.FifoChannel(1 << 16),
            allowed_origin=zenoh.Locality.REMOTE,
        )
        pub = session.declare_publisher(
            keys.state(run_id, swarm, uav_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        token = session.liveliness().declare_token(keys.alive(run_id, "uav", uav_id))
        tick_key = keys.tick(run_id)
        seq = 0
        while True:
            sample = sub.recv()
            if str(sample.key_expr) != tick_key:
                continue
            if sample.payload.to_bytes() == b"stop":
                break
            seq += 1
            pub.put(bench_state(run_id, uav_id, seq, seq))
        token.undeclare()
    finally:
        session.close()


def median_run(runs: list[dict[str, float]]) -> dict[str, float]:
    """Per-field medians of repeated runs."""
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "floor-agent":
        asyncio.run(floor_agent(*sys.argv[2:5]))
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "raw-agent":
        raw_agent(*sys.argv[2:5])
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "raw-clock":
        raw_clock(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
        return 0
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[9, 30, 50, 100])
    parser.add_argument(
        "--ticks-budget",
        type=int,
        default=6000,
        help="ticks per run = max(60, budget / N, 160000 / N²) (the last: small N runs last seconds too)",
    )
    parser.add_argument(
        "--per-process",
        default="auto",
        help="UAV agents per process of `full` (auto: max(5, ceil(N / 10)))",
    )
    parser.add_argument(
        "--engine",
        choices=["long-run", "as-launched"],
        default="long-run",
        help="the UAVs' step in `full`: a long run's (compiled where it would be), or this run length's",
    )
    parser.add_argument(
        "--repeat", type=int, default=3, help="full/floor pairs per N, interleaved; medians are reported"
    )
    from zenswarm.launch.supervisor import Binding

    parser.add_argument(
        "--cpu-binding",
        choices=get_args(Binding),
        default="auto",
        help="CPU binding of all three runs' processes, by the rule of `zenswarm launch` (default: auto)",
    )
    parser.add_argument(
        "--scheduler",
        choices=["batch", "normal"],
        default="batch",
        help="the Linux scheduling policy of every process of all three runs (default: batch, what "
        "`zenswarm launch` uses in lockstep, so that the floors run under the policy of `full`)",
    )
    args = parser.parse_args()
    from zenswarm.launch.supervisor import batch_scheduling
    from zenswarm.scenario import load_scenario

    # inherited by every child: the floors' processes and `full`'s launcher, whose own choice
    # ("auto": batch in lockstep) then agrees; "normal" passes `--scheduler normal` to it
    scheduler = "batch" if args.scheduler == "batch" and batch_scheduling() else "normal"

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            # a tick costs about N² (every UAV hears every other), so a run of budget / N ticks is
            # over in 3 s at N = 9 and a slow spell of the VM decides it: every run lasts ≈ 8 s
            ticks = max(60, args.ticks_budget // n, 160_000 // (n * n))
            scn = Path(tmp) / f"bench-{n}.toml"
            scn.write_text(scenario_toml(n, ticks))
            ids = load_scenario(scn).ids
            fulls: list[dict[str, float]] = []
            shareds: list[dict[str, float]] = []
            floors, raws = [], []
            k = per_process(n, args.per_process)
            for r in range(args.repeat):  # interleaved, so a slow spell of the machine hits all
                for runs, name, session in ((fulls, "full", "per-agent"), (shareds, "shared", "per-process")):
                    out = Path(tmp) / f"{name}-{n}-{r}"
                    runs.append(run_full(scn, out, n, args.cpu_binding, k, args.engine, scheduler, session))
                floors.append(run_floor(scn, Path(tmp) / f"floor-{n}-{r}", ids, args.cpu_binding))
                raws.append(run_raw(scn, Path(tmp) / f"raw-{n}-{r}", ids, args.cpu_binding))
            full, shared, floor, raw = (median_run(runs) for runs in (fulls, shareds, floors, raws))
            ratio = full["ticks_per_s"] / floor["ticks_per_s"] if floor["ticks_per_s"] else float("nan")
            pair_ratios = [a["ticks_per_s"] / b["ticks_per_s"] for a, b in zip(fulls, floors, strict=True)]
            row = {
                "n": n,
                "ticks": ticks,
                "per_process": k,
                "full_engine": full_env(n, k, args.engine).get("ZENSWARM_ENGINE", "as launched"),
                "full": full,
                "floor": floor,
                "raw": raw,
                "shared": shared,
                "shared_over_floor": shared["ticks_per_s"] / floor["ticks_per_s"],
                "ratio": ratio,
                "pair_ratios": pair_ratios,
                "runs": [fulls, floors, raws, shareds],
            }
            rows.append(row)
            spread = ", ".join(
                f"{a['ticks_per_s']:.0f}/{b['ticks_per_s']:.0f}/{c['ticks_per_s']:.0f}"
                for a, b, c in zip(fulls, floors, raws, strict=True)
            )
            print(
                f"N={n:4d} ticks={ticks:4d}  full (K={k}) {full['ticks_per_s']:7.1f} ticks/s "
                f"({full['rss_mb_per_uav']:.0f} MB/UAV)  floor {floor['ticks_per_s']:7.1f} ticks/s "
                f"({floor['rss_mb_per_uav']:.0f} MB/UAV)  ratio {ratio:.2f} "
                f"(pairs {min(pair_ratios):.2f}-{max(pair_ratios):.2f})  "
                f"raw {raw['ticks_per_s']:7.1f} ticks/s  shared session {shared['ticks_per_s']:7.1f} "
                f"ticks/s ({row['shared_over_floor']:.2f} x floor)   (runs full/floor/raw: {spread})",
                flush=True,
            )
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    (results / "lockstep.json").write_text(
        json.dumps(
            {
                "cpus": os.cpu_count(),
                "cpu_binding": args.cpu_binding,
                "engine": args.engine,
                "scheduler": scheduler,
                "rows": rows,
            },
            indent=1,
        )
        + "\n"
    )
    print(f"wrote {results / 'lockstep.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
