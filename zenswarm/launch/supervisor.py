"""Child processes of a launch: start (exec, never a bare fork of a zenoh process), watch, stop.

Every child runs in its own session (process group), so a Ctrl-C in the terminal reaches only the
launcher, which then stops the children in order: UAVs and clock, then the recorder (so it can
flush), then the router. Stopping is SIGTERM, then SIGKILL after a timeout; nothing is left
behind. The children's pids are written to `pids.json` in the run folder; their stderr goes to
`logs/<name>.log`.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Literal

Role = Literal["router", "recorder", "clock", "uav"]
STOP_ORDER: tuple[Role, ...] = ("uav", "clock", "recorder", "router")
PROJECT_ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Child:
    role: Role
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]
    exit_code: int | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def describe_exit(self) -> str:
        code = self.exit_code
        if code is None:
            return "is running"
        if code < 0:
            try:
                return f"died with signal {signal.Signals(-code).name.removeprefix('SIG')} ({-code})"
            except ValueError:
                return f"died with signal {-code}"
        return f"exited with code {code}"

    def last_error(self) -> str:
        """The last non-empty line of the child's log (usually its error message)."""
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return lines[-1].strip() if lines else ""


@dataclass
class Supervisor:
    out_dir: Path
    children: list[Child] = field(default_factory=list)

    def __post_init__(self) -> None:
        (self.out_dir / "logs").mkdir(parents=True, exist_ok=True)

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        path = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = str(PROJECT_ROOT) + (os.pathsep + path if path else "")
        env.setdefault("PYTHONUNBUFFERED", "1")
        return env

    def start(self, role: Role, name: str, module: str, args: list[str]) -> Child:
        log_path = self.out_dir / "logs" / f"{name}.log"
        log = open(log_path, "ab")  # noqa: SIM115 (closed in close_logs)
        proc = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=self.env(),
            start_new_session=True,
        )
        child = Child(role, name, proc, log_path, log)
        self.children.append(child)
        self.write_pids()
        return child

    def write_pids(self) -> None:
        pids = {"launcher": os.getpid(), **{c.name: c.pid for c in self.children}}
        tmp = self.out_dir / ".pids.json.tmp"
        tmp.write_text(json.dumps(pids, indent=1) + "\n")
        os.replace(tmp, self.out_dir / "pids.json")

    def poll(self) -> list[Child]:
        """Children that exited since the last call."""
        exited = []
        for c in self.children:
            if c.exit_code is None:
                code = c.proc.poll()
                if code is not None:
                    c.exit_code = code
                    exited.append(c)
        return exited

    def running(self, role: Role | None = None) -> list[Child]:
        return [c for c in self.children if c.exit_code is None and (role is None or c.role == role)]

    def stop_all(self, timeout: float = 5.0) -> None:
        """SIGTERM by role in `STOP_ORDER`, wait up to `timeout` per role, then SIGKILL; reap all."""
        for role in STOP_ORDER:
            group = self.running(role)
            for c in group:
                _signal(c, signal.SIGTERM)
            deadline = time.monotonic() + timeout
            for c in group:
                try:
                    c.exit_code = c.proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    _signal(c, signal.SIGKILL)
                    c.exit_code = c.proc.wait()
        self.poll()
        self.close_logs()

    def close_logs(self) -> None:
        for c in self.children:
            if not c.log.closed:
                c.log.close()


def _signal(child: Child, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        child.proc.send_signal(sig)
