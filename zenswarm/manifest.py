"""`manifest.json`: what makes a run folder traceable, written by every command that writes one.

`build_manifest` is pure: the command and its command line, the parameters and seeds, the input
files with their SHA-256, when and how long it ran, how it ended, and the environment (`environment`:
zenswarm's version and git revision when run from a checkout, Python and the version of every
installed dependency, the host). A run writes it when it starts (`outcome` "running") and again when
it ends, so even a killed run names itself.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from datetime import datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from zenswarm import __version__
from zenswarm.files import atomic_write

MANIFEST_FILE = "manifest.json"
FORMAT = 1
_PACKAGE_DIR = Path(__file__).resolve().parent
_FALLBACK = (
    "eclipse-zenoh",
    "numpy",
    "scipy",
    "msgspec",
    "tomli-w",
    "cma",
    "matplotlib",
    "tqdm",
    "cryptography",
)
"""The dependencies to report when zenswarm itself is not installed (a bare checkout)."""


def git_revision(folder: Path = _PACKAGE_DIR) -> str | None:
    """The commit of the git checkout holding `folder`, with `-dirty` if tracked files changed;
    None outside a checkout or without git."""
    git = ["git", "-C", str(folder)]
    try:  # both at once: each is a process start, which a loaded machine makes slow
        head = subprocess.Popen([*git, "rev-parse", "HEAD"], **_PIPES)
        changed = subprocess.Popen([*git, "status", "--porcelain", "--untracked-files=no"], **_PIPES)
    except OSError:
        return None
    try:
        rev, _ = head.communicate(timeout=5)
        dirty, _ = changed.communicate(timeout=10)
    except subprocess.SubprocessError:
        for proc in (head, changed):
            proc.kill()
            proc.wait()
        return None
    if head.returncode != 0:
        return None
    return str(rev).strip() + ("-dirty" if str(dirty).strip() else "")


_PIPES: dict[str, Any] = {"stdout": subprocess.PIPE, "stderr": subprocess.DEVNULL, "text": True}


def package_versions() -> dict[str, str]:
    """zenswarm's installed dependencies (the optional extras where installed, not the dev tools) and
    their versions."""
    try:
        wanted = [r.split(";")[0] for r in metadata.requires("zenswarm") or [] if 'extra == "dev"' not in r]
    except metadata.PackageNotFoundError:
        wanted = list(_FALLBACK)
    names = {_name(r) for r in wanted}
    out = {}
    for name in sorted(names):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def _name(requirement: str) -> str:
    for i, ch in enumerate(requirement):
        if not (ch.isalnum() or ch in "-_."):
            return requirement[:i]
    return requirement


def environment() -> dict[str, Any]:
    """Where and with what this process runs (reads git, the installed packages and the host)."""
    return {
        "zenswarm": __version__,
        "git_revision": git_revision(),
        "python": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "packages": package_versions(),
        "host": {
            "name": platform.node(),
            "platform": platform.platform(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
        },
    }


def file_digest(path: Path) -> str | None:
    """The SHA-256 of the file at `path`, or None if it cannot be read."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def build_manifest(
    *,
    command: str,
    argv: list[str],
    parameters: dict[str, Any] | None,
    seeds: dict[str, Any],
    inputs: dict[str, str | None],
    started: datetime,
    wall_s: float | None,
    outcome: str,
    env: dict[str, Any],
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The manifest of one run: `argv` the command line, `inputs` path → SHA-256, `started` an
    aware UTC time, `wall_s` None while it runs, `outcome` "running", "ok" or what ended it."""
    return {
        "format": FORMAT,
        "command": command,
        "command_line": argv,
        "cwd": os.getcwd(),
        "outcome": outcome,
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_s": None if wall_s is None else round(wall_s, 3),
        "seeds": seeds,
        "inputs": inputs,
        "parameters": parameters,
        **(extra or {}),
        **env,
    }


def write_manifest(out: Path, manifest: dict[str, Any]) -> Path:
    """Write `manifest` to `out/manifest.json` atomically; raises OSError."""
    path = out / MANIFEST_FILE
    atomic_write(path, (json.dumps(manifest, indent=1, default=str) + "\n").encode())
    return path
