"""The entry point of every service of docker/compose.yaml: `python docker/service.py ROLE`.

Roles: `setup` (a one-shot: a fresh run id and fresh credentials per `up`), `router`, `recorder`,
`clock` and `uav` (the one service that scales). Settings come from the environment: SCENARIO
(a path inside the image, default scenarios/paper-4.toml), MODE (lockstep | realtime), RATE
(realtime: sim seconds per wall second).

Volumes (mount points): /run-info holds `run-id` (and `done` once the recorder has ended); setup
writes one secrets volume per kind of service, each mounted at /secrets: the router's config and
dictionary, the clock's and the recorder's credentials, and every UAV's credentials in one volume
(replicas of one service share their volumes). /results/<run id>/ gets the recorder's outputs.

UAV identity: replica n of the `uav` service flies the n-th UAV of the scenario in canonical
(natural) order. A replica learns n from its own container name, which Compose numbers 1..N
(`<project>_uav_<n>` in v1, `<project>-uav-<n>` in v2): it reverse-resolves its own address
through Docker's embedded DNS (127.0.0.11), which answers with that name. Compose hands out the
numbers, so no two replicas can claim one UAV and no replica waits for another; a restarted
replica keeps its name and so its UAV.

End of a run: UAVs exit when their swarm arrives, the clock and the recorder at the Stop, the
recorder after writing its outputs; the recorder role then writes /run-info/done and the router
role stops its router on seeing it, so `docker compose up` returns once the outputs are there.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType

RUN_INFO = Path("/run-info")
SECRETS = Path("/secrets")
RESULTS = Path("/results")
VOLUMES = Path("/volumes")  # setup only: the secrets volumes, one folder per kind
STAGING = Path("/dev/shm/zenswarm-secrets")  # setup only, a tmpfs: no password in a container layer
KINDS = ("router", "clock", "recorder", "uav")
ROUTER = "tcp/router:7447"
DNS = ("127.0.0.11", 53)  # Docker's embedded DNS server
POLL_S = 0.5  # s, how often the router role looks for the recorder's end
_PTR, _IN = 12, 1


class SetupError(Exception):
    """A problem of the deployment (a name, a file); printed in one line, exit 2."""


def fresh_run_id(scenario_name: str, now: datetime, suffix: str) -> str:
    """`<scenario>-<UTC time>-<suffix>`, a valid run id (≤ 64 of [A-Za-z0-9._-])."""
    stamp = now.astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")
    tail = f"-{stamp}-{suffix}"
    return re.sub(r"[^A-Za-z0-9._-]", "-", scenario_name)[: 64 - len(tail)] + tail


def replica_number(container_name: str) -> int:
    """The replica number n of a Compose container name (`proj_uav_3`, `proj-uav-3.net.` → 3)."""
    label = container_name.split(".")[0]
    match = re.fullmatch(r".+[_-]([1-9][0-9]*)", label)
    if match is None:
        raise SetupError(f"container name {container_name!r} ends in no replica number")
    return int(match.group(1))


def uav_of_replica(n: int, ids: Sequence[str]) -> str:
    """The UAV id replica n (1-based) flies: the n-th of `ids` (the scenario's canonical order)."""
    if not 1 <= n <= len(ids):
        raise SetupError(f"replica {n}, but the scenario has {len(ids)} UAVs: scale uav to {len(ids)}")
    return ids[n - 1]


def ptr_query(ip: str, txid: int) -> bytes:
    """A DNS query (RFC 1035) for the PTR record of IPv4 address `ip`."""
    labels = [*reversed(ip.split(".")), "in-addr", "arpa"]
    qname = b"".join(bytes([len(p)]) + p.encode("ascii") for p in labels) + b"\0"
    return struct.pack("!6H", txid, 0x0100, 1, 0, 0, 0) + qname + struct.pack("!2H", _PTR, _IN)


def _name(msg: bytes, pos: int) -> tuple[str, int]:
    """The (possibly compressed) domain name at `pos` and the offset just after it."""
    labels: list[str] = []
    end = None
    for _ in range(128):  # bounds a malicious pointer loop
        if pos >= len(msg):
            raise ValueError("truncated name")
        length = msg[pos]
        if length & 0xC0 == 0xC0:
            if pos + 1 >= len(msg):
                raise ValueError("truncated pointer")
            end = pos + 2 if end is None else end
            pos = ((length & 0x3F) << 8) | msg[pos + 1]
        elif length == 0:
            return ".".join(labels), pos + 1 if end is None else end
        else:
            labels.append(msg[pos + 1 : pos + 1 + length].decode("ascii", "replace"))
            pos += 1 + length
    raise ValueError("name pointer loop")


def ptr_names(reply: bytes, txid: int) -> list[str]:
    """The PTR names in a DNS reply to the query `txid`; raises `ValueError` if it is no such reply."""
    if len(reply) < 12:
        raise ValueError("short reply")
    rid, flags, qd, an, _ns, _ar = struct.unpack("!6H", reply[:12])
    if rid != txid or not flags & 0x8000:
        raise ValueError("not the reply to our query")
    if flags & 0xF:
        raise ValueError(f"DNS error code {flags & 0xF}")
    pos = 12
    for _ in range(qd):
        pos = _name(reply, pos)[1] + 4
    names = []
    for _ in range(an):
        _owner, pos = _name(reply, pos)
        rtype, _cls, _ttl, rdlen = struct.unpack("!2HIH", reply[pos : pos + 10])
        pos += 10
        if rtype == _PTR:
            names.append(_name(reply, pos)[0])
        pos += rdlen
    return names


def own_container_name(tries: int = 20) -> str:
    """This container's name, from the embedded DNS (not /etc/hosts, which maps the container id)."""
    ip = socket.gethostbyname(socket.gethostname())
    txid = secrets.randbelow(1 << 16)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(1.0)
        for _ in range(tries):
            try:
                sock.sendto(ptr_query(ip, txid), DNS)
                names = ptr_names(sock.recv(4096), txid)
            except (OSError, ValueError):
                time.sleep(POLL_S)  # the embedded DNS may not know a just-started container yet
                continue
            if names:
                return names[0]
            time.sleep(POLL_S)
    raise SetupError(f"no name for {ip} from Docker's DNS at {DNS[0]} (not a Compose replica?)")


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def run_id() -> str:
    try:
        return (RUN_INFO / "run-id").read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise SetupError(f"{RUN_INFO / 'run-id'}: {exc.strerror} (did the setup service run?)") from None


def setup(scenario_path: Path) -> int:
    """A fresh run id and fresh credentials in the volumes; the previous run's are removed."""
    from zenswarm.launch.secrets import write_secrets
    from zenswarm.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    rid = fresh_run_id(scenario.name, datetime.now(UTC), secrets.token_hex(3))
    for name in ("done", "run-id"):
        (RUN_INFO / name).unlink(missing_ok=True)
    s = write_secrets(STAGING, rid, scenario, router_sees=SECRETS)
    try:
        owner = {"router.json5": "router", "users.txt": "router", "clock.json": "clock"}
        owner |= {"recorder.json": "recorder"} | {f"{u}.json": "uav" for u in scenario.ids}
        for kind in KINDS:
            for old in (VOLUMES / kind).iterdir():
                old.unlink()
        for path in sorted(s.folder.iterdir()):
            if path.name in owner:  # launcher.json stays behind: no launcher here
                _write_private(VOLUMES / owner[path.name] / path.name, path.read_bytes())
    finally:
        shutil.rmtree(STAGING, ignore_errors=True)
    _write_atomic(RUN_INFO / "run-id", rid + "\n")
    print(f"setup: run {rid}: {len(scenario.ids)} UAVs, credentials in {len(KINDS)} volumes")
    return 0


def _forwarding(child: subprocess.Popen[bytes]) -> None:
    def forward(sig: int, _frame: FrameType | None) -> None:
        child.send_signal(sig)

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, forward)


def router() -> int:
    """The router, until the recorder of this run has ended (or the router itself exits)."""
    rid = run_id()
    cmd = [sys.executable, "-m", "zenswarm.router", "--listen", "tcp/0.0.0.0:7447"]
    child = subprocess.Popen([*cmd, "--auth", str(SECRETS / "router.json5")])
    _forwarding(child)
    while child.poll() is None:
        try:
            done = json.loads((RUN_INFO / "done").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            done = None
        if isinstance(done, dict) and done.get("run_id") == rid:
            print(f"router: run {rid} recorded (recorder exit {done.get('exit_code')}); stopping")
            child.send_signal(signal.SIGINT)
            return child.wait()
        time.sleep(POLL_S)
    return child.returncode


def recorder(scenario: str, mode: str) -> int:
    """The recorder into /results/<run id>/; then `done` for the router and `latest` for the user."""
    rid = run_id()
    out = RESULTS / rid
    cmd = [sys.executable, "-m", "zenswarm.analysis", "record", "--scenario", scenario, "--run-id", rid]
    cmd += ["--connect", ROUTER, "--out", str(out), "--mode", mode]
    child = subprocess.Popen([*cmd, "--credentials", str(SECRETS / "recorder.json")])
    _forwarding(child)
    code = child.wait()
    if code == 0:
        latest = RESULTS / "latest"
        tmp = RESULTS / ".latest.tmp"
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(rid)
        os.replace(tmp, latest)
        print(f"recorder: outputs of run {rid} in results/{rid}/ (results/latest)")
    _write_atomic(RUN_INFO / "done", json.dumps({"run_id": rid, "exit_code": code}) + "\n")
    return code


def clock(scenario: str, mode: str, rate: str) -> int:
    cmd = [sys.executable, "-m", "zenswarm.sim_clock", "--scenario", scenario, "--run-id", run_id()]
    cmd += ["--connect", ROUTER, "--mode", mode, "--rate", rate, "--wait-for", "recorder/recorder"]
    os.execv(sys.executable, [*cmd, "--credentials", str(SECRETS / "clock.json")])


def uav(scenario: str) -> int:
    from zenswarm.scenario import load_scenario

    name = own_container_name()
    me = uav_of_replica(replica_number(name), load_scenario(Path(scenario)).ids)
    print(f"uav: container {name.split('.')[0]} flies {me}")
    cmd = [sys.executable, "-m", "zenswarm.agents", "--scenario", scenario, "--uav-id", me]
    cmd += ["--run-id", run_id(), "--connect", ROUTER]
    os.execv(sys.executable, [*cmd, "--credentials", str(SECRETS / f"{me}.json")])


def main(argv: Sequence[str]) -> int:
    from zenswarm.access import AccessError
    from zenswarm.scenario import ScenarioError

    if len(argv) != 1 or argv[0] not in ("setup", *KINDS):
        print(f"usage: python docker/service.py {{setup,{','.join(KINDS)}}}", file=sys.stderr)
        return 2
    role = argv[0]
    scenario = os.environ.get("SCENARIO", "scenarios/paper-4.toml")
    mode = os.environ.get("MODE", "lockstep")
    try:
        if role == "setup":
            return setup(Path(scenario))
        if role == "router":
            return router()
        if role == "recorder":
            return recorder(scenario, mode)
        if role == "clock":
            return clock(scenario, mode, os.environ.get("RATE", "1"))
        return uav(scenario)
    except (SetupError, ScenarioError, AccessError) as exc:
        print(f"{role}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
