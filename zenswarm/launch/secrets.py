"""A run's secrets folder: the router's config and users dictionary, one credentials file per service.

`write_secrets` makes the folder with mode 0700 and every file with mode 0600, both at creation
(never chmod'ed after, so there is no moment when they are readable by others), from fresh random
passwords (`zenswarm.access.new_credentials`). Layout::

    router.json5        usrpwd (-> users.txt), the run's ACL, and TLS files when used
    users.txt           the router's dictionary, `user:password` per line
    <principal>.json    {"user": ..., "password": ...} of each UAV id, clock, recorder, launcher

`zenswarm launch` writes it to `<out>/secrets/` and removes it when the run ends (a password is
worthless once its router is gone); `zenswarm credentials` writes one for a hand-made deployment.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from zenswarm.access import (
    Credentials,
    dictionary,
    encode_credentials,
    new_credentials,
    new_mesh,
    principals,
    router_overrides,
    tls_files,
)
from zenswarm.scenario import Scenario

ROUTER_CONFIG = "router.json5"
DICTIONARY = "users.txt"


@dataclass(frozen=True)
class Secrets:
    folder: Path
    router_config: Path
    credentials: dict[str, Path]  # principal -> its credentials file


def _create(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def write_secrets(
    folder: Path,
    run_id: str,
    scenario: Scenario,
    *,
    tls_dir: Path | None = None,
    router_sees: Path | None = None,
    mesh: bool = False,
    sessions: Sequence[Sequence[str]] = (),
) -> Secrets:
    """Fresh credentials of every principal of `scenario`'s run `run_id` in `folder` (replaced if it
    exists). `router_sees`: the folder's path as the router will see it (a container mount), for the
    paths inside `router.json5`; default `folder` itself, resolved; `tls_dir` is a certificates
    folder as the router sees it. With `mesh`, `router.json5` serves every router of a star
    mesh (`zenswarm.access.mesh_acl`; the router principal's password is in it and in
    users.txt). `sessions`: groups of UAV ids sharing a session, whose first id is their one
    principal (`zenswarm.access.owned_keys`). Raises `AccessError` (bad ids) or `OSError`."""
    hosted = {u for group in sessions for u in group[1:]}  # (no principals of their own)
    creds: dict[str, Credentials] = new_credentials(principals(u for u in scenario.ids if u not in hosted))
    uavs = [(u.swarm, u.id) for u in scenario.uavs]
    seen = router_sees or folder.resolve()
    tls = None if tls_dir is None else tls_files(tls_dir, "router")
    star = new_mesh() if mesh else None
    overrides = router_overrides(run_id, uavs, seen / DICTIONARY, tls, star, sessions)
    if folder.is_dir() and not folder.is_symlink():
        shutil.rmtree(folder)
    os.mkdir(folder, 0o700)
    routers = {} if star is None else {star.router.user: star.router}
    _create(folder / DICTIONARY, dictionary(creds | routers).encode())
    _create(folder / ROUTER_CONFIG, (json.dumps(overrides, indent=1) + "\n").encode())
    paths = {}
    for user, c in creds.items():
        paths[user] = folder / f"{user}.json"
        _create(paths[user], encode_credentials(c))
    return Secrets(folder, folder / ROUTER_CONFIG, paths)


def remove_secrets(folder: Path) -> None:
    """Delete a secrets folder (idempotent)."""
    shutil.rmtree(folder, ignore_errors=True)
