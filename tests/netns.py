"""Hosts for the tests made of Linux network namespaces: one per host, joined by a bridge.

`Lan(n)` (a context manager, root and iproute2 only) makes n+1 namespaces named after this
process's pid, so parallel runs never collide: a "switch" holding the bridge, and n hosts, each
with a loopback and one veth `eth0` at 10.RR.0.i/24 (i = 1..n), its peer on the switch's bridge.
Nothing is created in the root namespace (no device, no address, no route), so the host's own
iptables (a Docker daemon sets its FORWARD policy to DROP) never sees the traffic: bridged frames
cross only the switch namespace, whose firewall is empty. Leaving the block, also on an error,
kills what still runs in the namespaces (their own processes, by pid) and deletes them, which
removes the veths and the bridge with them; the namespaces of a run killed before it could are
deleted by the next one.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path
from types import TracebackType

import pytest


def unavailable() -> str | None:
    """Why namespaces cannot be made here (the reason to skip), or None."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if shutil.which("ip") is None or shutil.which("ss") is None:
        return "network namespaces need iproute2 (the `ip` and `ss` commands)"
    return None


def ip(*args: str, ns: str | None = None) -> None:
    """Run `ip ARGS` (in namespace `ns`); fail the test with ip's own message."""
    cmd = ["ip", *(["-n", ns] if ns else []), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(cmd)}: {done.stderr.strip()}")


class Lan:
    """`n` hosts on one switch; `host(i)` is the namespace of host i (1..n), `addr(i)` its address."""

    def __init__(self, n: int) -> None:
        pid = os.getpid()
        self.prefix = f"zs{pid}"
        self.subnet = f"10.{100 + pid % 150}.0"
        self.switch = f"{self.prefix}-sw"
        self.hosts = [f"{self.prefix}-h{i}" for i in range(1, n + 1)]

    def host(self, i: int) -> str:
        return self.hosts[i - 1]

    def addr(self, i: int) -> str:
        return f"{self.subnet}.{i}"

    def __enter__(self) -> Lan:
        _remove_orphans()
        try:
            for ns in (self.switch, *self.hosts):
                ip("netns", "add", ns)
                ip("link", "set", "lo", "up", ns=ns)
            ip("link", "add", "br0", "type", "bridge", ns=self.switch)
            ip("link", "set", "br0", "up", ns=self.switch)
            for i, ns in enumerate(self.hosts, 1):
                port = f"p{i}"
                ip(
                    "link",
                    "add",
                    "eth0",
                    "netns",
                    ns,
                    "type",
                    "veth",
                    "peer",
                    "name",
                    port,
                    "netns",
                    self.switch,
                )
                ip("link", "set", port, "master", "br0", ns=self.switch)
                ip("link", "set", port, "up", ns=self.switch)
                ip("addr", "add", f"{self.addr(i)}/24", "dev", "eth0", ns=ns)
                ip("link", "set", "eth0", "up", ns=ns)
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc: object | TracebackType) -> None:
        self.remove()

    def cut(self, i: int) -> None:
        """Take host i's link down (its veth: frames to and from it vanish, no TCP reset)."""
        ip("link", "set", "eth0", "down", ns=self.host(i))

    def wait_listening(self, i: int, port: int, timeout: float = 30.0) -> None:
        """Block until something on host i listens on TCP `port` (`ss` in its namespace), or fail."""
        deadline = time.monotonic() + timeout
        cmd = ["ss", "-N", self.host(i), "-Hltn", "sport", "=", f":{port}"]
        while not subprocess.run(cmd, capture_output=True, text=True, timeout=30).stdout.strip():
            if time.monotonic() > deadline:
                pytest.fail(f"nothing listens on port {port} of {self.host(i)} after {timeout:.0f} s")
            time.sleep(0.05)  # polling a socket condition

    def exec(self, i: int) -> list[str]:
        """The command prefix that runs a program on host i."""
        return ["ip", "netns", "exec", self.host(i)]

    def remove(self) -> None:
        """Kill every process left in our namespaces, then delete them (idempotent)."""
        for ns in (*self.hosts, self.switch):
            _delete(ns)


def _pids(ns: str) -> list[str]:
    return subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()


def _delete(ns: str) -> None:
    """Kill what runs in namespace `ns` (by pid), then delete it; nothing if it does not exist."""
    if not Path(f"/run/netns/{ns}").exists():
        return
    pids = _pids(ns)
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)
    deadline = time.monotonic() + 10
    while pids and time.monotonic() < deadline:  # a namespace in use cannot be deleted
        pids = _pids(ns)
        time.sleep(0.05)
    subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


def _remove_orphans() -> None:
    """Delete the namespaces of a test run that was killed before it could (its pid is gone)."""
    folder = Path("/run/netns")
    for path in sorted(folder.glob("zs*-*")) if folder.is_dir() else []:
        m = re.fullmatch(r"zs(\d+)-(sw|h\d+)", path.name)
        if m and not Path(f"/proc/{m.group(1)}").exists():
            _delete(path.name)
