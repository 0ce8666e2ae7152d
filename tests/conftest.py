"""Shared fixtures: a real zenoh router (a subprocess on a free loopback port, multicast and gossip
off) for the bus tests, and the project's Python environment for child processes."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_accepting(endpoint: str, proc: subprocess.Popen[bytes], timeout: float = 15.0) -> None:
    """Block until the router accepts TCP connections (a condition, polled), or fail."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"router exited with {proc.returncode}"
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)  # polling a socket condition, not synchronising on time
    pytest.fail(f"router on {endpoint} not accepting after {timeout} s")


@pytest.fixture
def router() -> Iterator[str]:
    """A router process on a free loopback port; yields its endpoint, stops it afterwards."""
    endpoint = free_endpoint()
    proc = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.router", "--listen", endpoint, "--insecure"],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_accepting(endpoint, proc)
        yield endpoint
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
