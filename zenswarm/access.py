"""Who may do what on a run's router: principals, per-run credentials and the router's ACL (pure).

A run has one Zenoh user per UAV (its id) plus `clock`, `recorder`, `launcher` and `observer`. Each gets a
random password (`new_credentials`); the router checks them (usrpwd) and enforces `router_acl`:
default deny; every principal may subscribe and query under the run root; each may put only on
the keys it owns (`owned_keys`) and declare only its own liveliness token. Zenoh's ACL has no
username templating, so there is one subject and one rule pair per principal.

`router_overrides` is the router's config (usrpwd dictionary, ACL, TLS files) as a plain dict
that the launcher writes as JSON5 and `zenswarm.bus.run_router` inserts over `router.json5`.
Nothing here touches zenoh or the file system, except reading a service's own credentials file
(`load_credentials`, `auth_from_args`, which also gives the services their two flags).
"""

from __future__ import annotations

import argparse
import ipaddress
import secrets
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import msgspec

from zenswarm import keys
from zenswarm.files import read_input

SERVICES: Final = ("clock", "recorder", "launcher", "observer")
"""The principals that are not UAVs (each its own Zenoh user). `observer` (the live view, `echo`)
only reads: it owns no key and no token."""
PASSWORD_BYTES: Final = 32
"""Entropy of a generated password (bytes; URL-safe base64, so no ':' for the dictionary)."""
READ: Final = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
DELIVER: Final = [*READ, "put", "delete", "reply", "declare_queryable", "liveliness_token"]


class AccessError(ValueError):
    """Bad credentials input or a scenario whose ids cannot be principals; one line."""


class Credentials(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One Zenoh user's name and password (a service's credentials file, JSON)."""

    user: str
    password: str

    def __repr__(self) -> str:  # never print a password by accident (a log line, a traceback)
        return f"Credentials(user={self.user!r}, password='***')"


class TlsFiles(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """PEM files of a TLS endpoint: the CA to trust, and this side's certificate and key (mTLS)."""

    ca: str
    cert: str
    key: str


class Auth(msgspec.Struct, frozen=True):
    """What a client session authenticates with: usrpwd credentials and/or mutual TLS files."""

    credentials: Credentials | None = None
    tls: TlsFiles | None = None

    @property
    def user(self) -> str:
        return self.credentials.user if self.credentials is not None else "(none)"


def principals(uav_ids: Iterable[str]) -> tuple[str, ...]:
    """Every Zenoh user of a run: the UAV ids, then `SERVICES`; a UAV named like a service is an error."""
    ids = tuple(uav_ids)
    clash = sorted(set(ids) & set(SERVICES))
    if clash:
        raise AccessError(f"UAV id {clash[0]!r} is reserved for a service principal ({', '.join(SERVICES)})")
    return (*ids, *SERVICES)


def new_credentials(users: Iterable[str]) -> dict[str, Credentials]:
    """A fresh random password per user (`secrets`, `PASSWORD_BYTES` of entropy)."""
    return {u: Credentials(u, secrets.token_urlsafe(PASSWORD_BYTES)) for u in users}


def dictionary(credentials: Mapping[str, Credentials]) -> str:
    """The router's usrpwd dictionary: one `user:password` line per user."""
    return "".join(f"{c.user}:{c.password}\n" for c in credentials.values())


def owned_keys(
    run_id: str, uavs: Sequence[tuple[str, str]], sessions: Sequence[Sequence[str]] = ()
) -> dict[str, tuple[list[str], list[str]]]:
    """Per principal: (the keys it may put on, the liveliness token keys it may declare).

    `uavs` are (swarm, id) pairs; the layout is `zenswarm.keys`'s. `sessions`: groups of UAV ids
    that share one session (`launch --session per-process`); a group's first id is then the
    principal of every key of the group, and the others are no principals."""
    owned: dict[str, tuple[list[str], list[str]]] = {
        u: (
            [keys.own_states(run_id, swarm, u), keys.stats(run_id, u), keys.control(run_id, "uav", u)],
            [keys.alive(run_id, "uav", u)],
        )
        for swarm, u in uavs
    }
    for group in sessions:
        if not group or any(u not in owned for u in group):
            raise AccessError(f"a shared session of UAVs {', '.join(group)}: not all are UAVs of the run")
        head = owned[group[0]]
        for u in group[1:]:
            puts, tokens = owned.pop(u)
            head[0].extend(puts)
            head[1].extend(tokens)
    principals(owned)  # (raises on a UAV id that is a service's name)
    owned["clock"] = (
        [keys.tick(run_id), keys.control(run_id, "clock", keys.CLOCK_ID)],
        [keys.alive(run_id, "clock", keys.CLOCK_ID)],
    )
    owned["recorder"] = (
        [keys.metrics(run_id, "recorder"), keys.control(run_id, "recorder", "recorder")],
        [keys.alive(run_id, "recorder", "recorder")],
    )
    owned["launcher"] = ([keys.control(run_id, "launcher", "launcher")], [])
    owned["observer"] = ([], [])
    return owned


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    }


def router_acl(
    run_id: str, uavs: Sequence[tuple[str, str]], sessions: Sequence[Sequence[str]] = ()
) -> dict[str, Any]:
    """The router's `access_control` block for a run of `uavs` ((swarm, id) pairs): default deny;
    everyone reads under the run root and is delivered everything there; each principal puts only
    on its own keys and declares only its own token (`sessions`: see `owned_keys`)."""
    root = f"{keys.run_root(run_id)}/**"
    owned = owned_keys(run_id, uavs, sessions)
    everyone = list(owned)
    rules = [_rule("read", "ingress", READ, [root]), _rule("deliver", "egress", DELIVER, [root])]
    subjects: list[dict[str, Any]] = [{"id": "everyone", "usernames": everyone}]
    policies: list[dict[str, Any]] = [{"rules": ["read", "deliver"], "subjects": ["everyone"]}]
    for n, (user, (puts, tokens)) in enumerate(owned.items()):
        if not puts and not tokens:  # (a reader: the `everyone` policy is all it has)
            continue
        subject, mine = f"p{n}", []
        for kind, key_exprs in (("put", puts), ("liveliness_token", tokens)):
            if key_exprs:
                rule = f"p{n}-{kind}"
                rules.append(_rule(rule, "ingress", [kind], key_exprs))
                mine.append(rule)
        subjects.append({"id": subject, "usernames": [user]})
        policies.append({"rules": mine, "subjects": [subject]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_overrides(
    run_id: str,
    uavs: Sequence[tuple[str, str]],
    dictionary_file: Path,
    tls: TlsFiles | None = None,
    mesh: Mesh | None = None,
    sessions: Sequence[Sequence[str]] = (),
) -> dict[str, Any]:
    """The router's config over `router.json5`: usrpwd against `dictionary_file`, the run's ACL
    (`sessions`: see `owned_keys`),
    and with `tls` a TLS listener that requires client certificates signed by its CA (mTLS).
    With `mesh`, the same file serves every router of a mesh (`mesh_acl`): it opens its links to
    other routers as `mesh.router`."""
    usrpwd: dict[str, str] = {"dictionary_file": str(dictionary_file)}
    acl = router_acl(run_id, uavs, sessions)
    if mesh is not None:
        usrpwd |= {"user": mesh.router.user, "password": mesh.router.password}
        acl = mesh_acl(acl, run_id, mesh.hub_zid, certified=tls is not None)
    transport: dict[str, Any] = {"auth": {"usrpwd": usrpwd}}
    if tls is not None:
        transport["link"] = {
            "protocols": ["tls"],
            "tls": {
                "root_ca_certificate": tls.ca,
                "listen_certificate": tls.cert,
                "listen_private_key": tls.key,
                "enable_mtls": True,
            },
        }
        if mesh is not None:  # a leaf presents the router's certificate on the link it opens
            transport["link"]["tls"] |= {"connect_certificate": tls.cert, "connect_private_key": tls.key}
    return {"transport": transport, "access_control": acl}


def client_tls(tls: TlsFiles) -> dict[str, Any]:
    """A client's `transport/link/tls` block (mTLS: it presents its own certificate)."""
    return {
        "root_ca_certificate": tls.ca,
        "connect_certificate": tls.cert,
        "connect_private_key": tls.key,
        "enable_mtls": True,
    }


def load_credentials(path: Path) -> Credentials:
    """A service's credentials file (JSON `{"user": ..., "password": ...}`); raises `AccessError`
    with one line naming the file, the field and the problem."""
    data = read_input(path, AccessError)
    try:
        creds = msgspec.json.decode(data, type=Credentials)
    except msgspec.ValidationError as exc:
        raise AccessError(f"{path}: {exc}") from None
    except msgspec.DecodeError as exc:
        raise AccessError(f"{path}: not JSON ({exc})") from None
    if not creds.user or any(c in creds.user for c in ": \t\r\n"):
        raise AccessError(f"{path}: `user` must be non-empty, without ':' or white space")
    if not creds.password or any(c in creds.password for c in "\r\n"):
        raise AccessError(f"{path}: `password` must be non-empty and one line")
    return creds


def encode_credentials(creds: Credentials) -> bytes:
    return msgspec.json.encode(creds) + b"\n"


def is_loopback(endpoint: str) -> bool:
    """Whether `endpoint` (`tcp/HOST:PORT`, `tls/...`) listens or connects on loopback only."""
    host = endpoint.split("/", 1)[-1].split("#")[0].split("?")[0].rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_warning(endpoint: str) -> str | None:
    """The warning for a router reachable off this host without TLS (passwords in clear), or None."""
    if endpoint.startswith("tls/") or is_loopback(endpoint):
        return None
    return (
        f"warning: {endpoint} is reachable from other hosts without TLS: passwords and traffic "
        "cross the network in clear (use --tls DIR from `zenswarm certs`)"
    )


INSECURE_WARNING: Final = (
    "WARNING: --insecure: authentication and access control are OFF; any process that reaches "
    "the router can read and forge every message of the run"
)


def tls_files(folder: Path, name: str) -> TlsFiles:
    """The files of `name` in a `zenswarm certs` folder: `ca.pem`, `<name>.pem`, `<name>.key`."""
    return TlsFiles(str(folder / "ca.pem"), str(folder / f"{name}.pem"), str(folder / f"{name}.key"))


def add_auth_arguments(parser: argparse.ArgumentParser) -> None:
    """A service's `--credentials FILE` and `--tls DIR` flags."""
    parser.add_argument(
        "--credentials",
        type=Path,
        metavar="FILE",
        help="this service's credentials file (JSON: user, password)",
    )
    parser.add_argument(
        "--tls",
        type=Path,
        metavar="DIR",
        help="certificates folder (zenswarm certs): connect over mutual TLS with <user>.pem/.key",
    )


def auth_from_args(args: argparse.Namespace, user: str) -> Auth | None:
    """The `Auth` of a service's flags (None: neither given) for the principal `user`; raises
    `AccessError` on bad input (a credentials file of another user, too: the ACL would silently
    drop everything the service publishes)."""
    if args.credentials is None:
        if args.tls is not None:
            raise AccessError("--tls needs --credentials (the certificate is the user's)")
        return None
    creds = load_credentials(args.credentials)
    if creds.user != user:
        raise AccessError(f"{args.credentials}: `user` is {creds.user!r}; this service is {user!r}")
    tls = None
    if args.tls is not None:
        tls = tls_files(args.tls, creds.user)
        for f in (tls.ca, tls.cert, tls.key):
            if not Path(f).is_file():
                raise AccessError(f"--tls {args.tls}: no file {Path(f).name}")
    return Auth(creds, tls)


ROUTER_USER: Final = "router"
"""The Zenoh user a router of a mesh opens its links to other routers as (not a service)."""
HUB_SUBJECT: Final = "hub"
"""The ACL subject that names the hub of a mesh by its Zenoh id."""


class Mesh(msgspec.Struct, frozen=True):
    """A star of routers: the router principal's credentials and the hub's Zenoh id (hex)."""

    router: Credentials
    hub_zid: str


def new_mesh() -> Mesh:
    """Fresh router credentials and a random hub id (128 bits; zenoh refuses a leading 0)."""
    zid = secrets.token_hex(16)
    return Mesh(Credentials(ROUTER_USER, secrets.token_urlsafe(PASSWORD_BYTES)), "a" + zid[1:])


def mesh_acl(acl: dict[str, Any], run_id: str, hub_zid: str, *, certified: bool = False) -> dict[str, Any]:
    """`acl` (a `router_acl`) for every router of a star mesh: the links between routers relay
    everything under the run root, both ways. usrpwd authenticates only the side that opens a
    link, so the hub knows each leaf by its user (`ROUTER_USER`) and a leaf knows the hub, which
    it connected to, by its Zenoh id (`hub_zid`), which is claimed, not proven. `certified`
    (mutual TLS): both subjects also need the router's certificate (its common name), which
    proves the hub. Each router still holds its own clients to their own keys, so a UAV's
    credentials forge nothing on any router."""
    root = f"{keys.run_root(run_id)}/**"
    cert = {"cert_common_names": [ROUTER_USER]} if certified else {}
    return acl | {
        "rules": [*acl["rules"], _rule("relay", "ingress", DELIVER, [root])],
        "subjects": [
            *acl["subjects"],
            {"id": "routers", "usernames": [ROUTER_USER], **cert},
            {"id": HUB_SUBJECT, "zids": [hub_zid], **cert},
        ],
        "policies": [
            *acl["policies"],
            {"rules": ["relay", "deliver"], "subjects": ["routers", HUB_SUBJECT]},
        ],
    }


def hub_zid_of(overrides: Mapping[str, Any]) -> str | None:
    """The hub's Zenoh id in a generated router config (`mesh_acl`), or None (no mesh)."""
    subjects = overrides.get("access_control", {}).get("subjects", [])
    for subject in subjects if isinstance(subjects, list) else []:
        if isinstance(subject, dict) and subject.get("id") == HUB_SUBJECT:
            zids = subject.get("zids")
            if isinstance(zids, list) and len(zids) == 1 and isinstance(zids[0], str):
                return zids[0]
    return None
