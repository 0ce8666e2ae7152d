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
import re
import subprocess
import sys
from datetime import datetime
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
    their versions, read from the `*.dist-info` folders on `sys.path` as `importlib.metadata` finds
    them (first on the path wins), without its import and e-mail parser (≈ 30 ms a run)."""
    dists = _distributions()
    own = dists.get("zenswarm")
    wanted = list(_FALLBACK) if own is None else _requires(own[1])
    out = {}
    for name in sorted({_name(r) for r in wanted}):
        found = dists.get(_normal(name))
        if found is not None:
            out[name] = found[0]
    return out


def _distributions() -> dict[str, tuple[str, Path]]:
    """Normalised name -> (version, dist-info folder) of every distribution on `sys.path`."""
    out: dict[str, tuple[str, Path]] = {}
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for folder in names:
            if folder.endswith(".dist-info") and "-" in folder:
                name, version = folder[: -len(".dist-info")].rsplit("-", 1)
                out.setdefault(_normal(name), (version, Path(entry or ".") / folder))
    return out


def _requires(dist_info: Path) -> list[str]:
    """The `Requires-Dist` lines of a dist-info's METADATA, without the dev extra's."""
    try:
        text = (dist_info / "METADATA").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return list(_FALLBACK)
    head = text.split("\n\n", 1)[0]  # the headers end at the first blank line
    lines = [
        ln[len("Requires-Dist:") :].strip() for ln in head.splitlines() if ln.startswith("Requires-Dist:")
    ]
    return [ln.split(";")[0] for ln in lines if 'extra == "dev"' not in ln]


def _normal(name: str) -> str:
    """A distribution name normalised as PEP 503 does (`Eclipse_Zenoh` -> `eclipse-zenoh`)."""
    return re.sub(r"[-_.]+", "-", name).lower()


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
