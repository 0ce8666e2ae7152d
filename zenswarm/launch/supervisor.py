"""Child processes of a launch: start (exec, never a bare fork of a zenoh process), watch, stop.

Every child runs in its own session (process group), so a Ctrl-C in the terminal reaches only the
launcher, which then stops the children in order: UAVs and clock, then the recorder (so it can
flush), then the router. Stopping is SIGTERM, then SIGKILL after a timeout; nothing is left
behind. The children's pids are written to `pids.json` in the run folder; their stderr goes to
`logs/<name>.log`. Each child is told the launcher's pid (`lifecycle.PARENT_ENV`) and, started
with `--watch-parent`, dies with it (a `kill -9` of the launcher leaves nothing running). With
`cpus`, each child is bound to one of them, round-robin in start order (`bind`), right after exec
and before it starts any thread, so all its threads inherit the binding.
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

from zenswarm.files import atomic_write
from zenswarm.lifecycle import PARENT_ENV

Role = Literal["router", "recorder", "clock", "uav", "view"]
STOP_ORDER: tuple[Role, ...] = ("view", "uav", "clock", "recorder", "router")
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

    def stopped(self) -> bool:
        """Whether the child is running but stopped (SIGSTOP, a debugger; Linux /proc)."""
        if self.exit_code is not None:
            return False
        try:
            stat = Path(f"/proc/{self.pid}/stat").read_text()
        except OSError:
            return False
        return stat.rsplit(")", 1)[-1].split()[:1] in (["T"], ["t"])

    def last_error(self) -> str:
        """The last non-empty line of the child's log (usually its error message)."""
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return lines[-1].strip() if lines else ""


def bind(pid: int, cpu: int) -> None:
    """Bind process `pid` (its threads started from now on) to CPU `cpu` (Linux)."""
    with contextlib.suppress(ProcessLookupError):  # it died at once: `poll` reports that
        os.sched_setaffinity(pid, {cpu})


def usable_cpus() -> tuple[int, ...]:
    """The CPUs this process may run on (its affinity mask, e.g. a container's CPU set), sorted;
    () where the platform cannot bind processes (not Linux)."""
    if not hasattr(os, "sched_setaffinity"):
        return ()
    return tuple(sorted(os.sched_getaffinity(0)))


Binding = Literal["auto", "round-robin", "none"]


Scheduler = Literal["auto", "batch", "normal"]


def batch_scheduling() -> bool:
    """Put the calling thread under Linux's SCHED_BATCH, so that every process it starts from now
    on runs there too (the policy is inherited); False where the platform has none.

    Lockstep is a throughput job: every tick ends at a barrier, so only the CPU time spent counts,
    not how soon a woken thread runs. Under the normal policy each put of a UAV's state wakes
    zenoh's sending thread, which preempts the UAV's main thread at once (1000 UAVs on 2 cores:
    ≈ 8 500 involuntary context switches a second); a batch thread is not preempted on wake-up."""
    if not hasattr(os, "SCHED_BATCH"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except OSError:
        return False
    return True


def binding_cpus(binding: Binding, n_processes: int, *, uneven: bool = False) -> tuple[int, ...]:
    """The CPUs to bind `n_processes` children to, round-robin; () for none.

    Bound, a process keeps its caches warm: with 12 processes on 2 cores (N = 9) lockstep ran
    15-30 % faster (benchmarks/README.md). "auto" binds only when the processes outnumber the
    CPUs, so that several small launches on a big machine (a sweep) do not pile onto its first CPUs,
    and not when their work is `uneven` (spatial interest: a process's work follows where its UAVs
    fly, and only a free scheduler can even it out; 1000 UAVs flew 25-35 % faster unbound).
    """
    cpus = usable_cpus()
    if binding == "none" or (binding == "auto" and (n_processes <= len(cpus) or uneven)):
        return ()
    return cpus


class RoundRobin:
    """Binds each process it is given to the next of `cpus` (none if empty), in turn."""

    def __init__(self, cpus: tuple[int, ...]) -> None:
        self.cpus = cpus
        self._given = 0

    def __call__(self, pid: int) -> None:
        if self.cpus:
            bind(pid, self.cpus[self._given % len(self.cpus)])
        self._given += 1


@dataclass
class Supervisor:
    out_dir: Path
    cpus: tuple[int, ...] = ()  # bind the children to these, round-robin; () leaves them free
    children: list[Child] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._bind = RoundRobin(self.cpus)
        (self.out_dir / "logs").mkdir(parents=True, exist_ok=True)

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        path = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = str(PROJECT_ROOT) + (os.pathsep + path if path else "")
        env.setdefault("PYTHONUNBUFFERED", "1")
        env[PARENT_ENV] = str(os.getpid())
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
        self._bind(proc.pid)
        child = Child(role, name, proc, log_path, log)
        self.children.append(child)
        self.write_pids()
        return child

    def write_pids(self) -> None:
        pids = {"launcher": os.getpid(), **{c.name: c.pid for c in self.children}}
        atomic_write(self.out_dir / "pids.json", (json.dumps(pids, indent=1) + "\n").encode())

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
