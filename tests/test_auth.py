"""Authentication and access control on the bus.

* the ACL generator (pure): default deny, everyone reads under the run root, each principal puts
  only on its own keys and declares only its own token; the secrets folder's modes;
* a real router with a generated config: no credentials, a wrong password or an unknown user
  cannot open a session (one line naming endpoint and user, exit 2 for a service); a UAV's
  credentials publish its own state but not another UAV's;
* during a lockstep launch, a UAV's credentials cannot forge another UAV's state, a tick, a Stop
  or a Left: the flight equals the engine bit for bit. With --insecure the same forgeries (which
  the decoder cannot tell apart: right key, right sender) do change the flight.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import msgspec
import numpy as np
import pytest

from tests.conftest import ROOT, child_env, free_endpoint, wait_accepting
from zenswarm import keys
from zenswarm.access import (
    SERVICES,
    AccessError,
    Auth,
    Credentials,
    load_credentials,
    owned_keys,
    principals,
    router_acl,
)
from zenswarm.launch.secrets import write_secrets
from zenswarm.scenario import load_scenario
from zenswarm.trajectory import Trajectory

RUN = "run-a"
UAVS = [("A", "uav1"), ("A", "uav2"), ("B", "uav3")]


def puts_of(acl: dict[str, object], user: str) -> tuple[set[str], set[str]]:
    """(keys `user` may put on, token keys it may declare) by the ACL's own rules and policies."""
    rules = {r["id"]: r for r in acl["rules"]}  # type: ignore[attr-defined]
    subjects = {s["id"] for s in acl["subjects"] if user in s["usernames"]}  # type: ignore[attr-defined]
    puts: set[str] = set()
    tokens: set[str] = set()
    for policy in acl["policies"]:  # type: ignore[attr-defined]
        if subjects & set(policy["subjects"]):
            for rid in policy["rules"]:
                rule = rules[rid]
                if "ingress" in rule["flows"] and rule["permission"] == "allow":
                    if "put" in rule["messages"]:
                        puts |= set(rule["key_exprs"])
                    if "liveliness_token" in rule["messages"]:
                        tokens |= set(rule["key_exprs"])
    return puts, tokens


def test_the_acl_denies_by_default_and_lets_everyone_read_the_run() -> None:
    acl = router_acl(RUN, UAVS)
    assert acl["enabled"] is True
    assert acl["default_permission"] == "deny"
    read = next(r for r in acl["rules"] if r["id"] == "read")
    assert read["key_exprs"] == [f"{keys.run_root(RUN)}/**"]
    assert {"declare_subscriber", "query", "declare_liveliness_subscriber"} <= set(read["messages"])
    assert "put" not in read["messages"]
    everyone = next(s for s in acl["subjects"] if s["id"] == "everyone")
    assert sorted(everyone["usernames"]) == sorted(["uav1", "uav2", "uav3", *SERVICES])


def test_each_principal_puts_only_on_its_own_keys() -> None:
    acl = router_acl(RUN, UAVS)
    assert puts_of(acl, "uav1") == (
        {keys.own_states(RUN, "A", "uav1"), keys.stats(RUN, "uav1"), keys.control(RUN, "uav", "uav1")},
        {keys.alive(RUN, "uav", "uav1")},
    )
    assert puts_of(acl, "uav3")[0] == {
        keys.own_states(RUN, "B", "uav3"),
        keys.stats(RUN, "uav3"),
        keys.control(RUN, "uav", "uav3"),
    }
    assert puts_of(acl, "clock") == (
        {keys.tick(RUN), keys.control(RUN, "clock", "clock")},
        {keys.alive(RUN, "clock", "clock")},
    )
    assert puts_of(acl, "recorder") == (
        {keys.metrics(RUN, "recorder"), keys.control(RUN, "recorder", "recorder")},
        {keys.alive(RUN, "recorder", "recorder")},
    )
    assert puts_of(acl, "launcher") == ({keys.control(RUN, "launcher", "launcher")}, set())
    assert puts_of(acl, "stranger") == (set(), set())
    # no key is writable by two principals, and none is a wildcard
    owners: dict[str, str] = {}
    for user in principals(u for _, u in UAVS):
        puts, tokens = puts_of(acl, user)
        for key in puts | tokens:
            assert "*" not in key.replace("/state/*/", "/state/cell/")  # (own state keys: any cell)
            assert owners.setdefault(key, user) == user, (key, user, owners[key])


def test_a_shared_session_puts_on_the_keys_of_its_own_uavs_only() -> None:
    """`launch --session per-process`: the process's user (its first UAV) owns its UAVs' keys."""
    acl = router_acl(RUN, UAVS, sessions=[["uav1", "uav2"]])
    alone = router_acl(RUN, UAVS)
    for key_sets in zip(puts_of(acl, "uav1"), puts_of(alone, "uav1"), puts_of(alone, "uav2"), strict=True):
        assert key_sets[0] == key_sets[1] | key_sets[2]
    assert puts_of(acl, "uav2") == (set(), set())  # no principal of its own: it cannot even read
    assert "uav2" not in next(s for s in acl["subjects"] if s["id"] == "everyone")["usernames"]
    assert puts_of(acl, "uav3") == puts_of(alone, "uav3")
    with pytest.raises(AccessError, match="not all are UAVs of the run"):
        router_acl(RUN, UAVS, sessions=[["uav1", "clock"]])


def test_the_acl_follows_the_key_layout_of_the_services() -> None:
    """Every key a service publishes on is owned by that service (keys.sender_of agrees)."""
    for user, (puts, tokens) in owned_keys(RUN, UAVS).items():
        for key in puts:
            assert keys.sender_of(key) in (user, keys.CLOCK_ID if user == "clock" else user)
        for key in tokens:
            assert key.rsplit("/", 1)[-1] in (user, keys.CLOCK_ID)


def test_a_uav_named_like_a_service_is_refused() -> None:
    with pytest.raises(AccessError, match="'clock' is reserved"):
        router_acl(RUN, [("A", "clock")])


def test_the_secrets_folder_is_private_from_creation(tmp_path: Path) -> None:
    scenario = load_scenario(ROOT / "scenarios" / "t1.toml")
    old = os.umask(0)  # modes must not depend on a restrictive umask: they are given at creation
    try:
        s = write_secrets(tmp_path / "secrets", "r1", scenario)
        again = write_secrets(tmp_path / "again", "r1", scenario)
    finally:
        os.umask(old)
    assert stat.S_IMODE(s.folder.stat().st_mode) == 0o700
    files = sorted(s.folder.iterdir())
    assert {p.name for p in files} == {"router.json5", "users.txt", "a1.json", "b2.json"} | {
        f"{u}.json" for u in SERVICES
    }
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in files)
    creds = {u: load_credentials(p) for u, p in s.credentials.items()}
    assert {c.user for c in creds.values()} == set(creds)
    assert creds["a1"].password not in repr(creds["a1"]) + repr(Auth(creds["a1"]))
    passwords = [c.password for c in creds.values()]
    assert len(set(passwords)) == len(passwords) and min(map(len, passwords)) >= 40
    assert not set(passwords) & {load_credentials(p).password for p in again.credentials.values()}
    users = (s.folder / "users.txt").read_text().splitlines()
    assert sorted(users) == sorted(f"{c.user}:{c.password}" for c in creds.values())
    config = json.loads(s.router_config.read_text())
    assert config["transport"]["auth"]["usrpwd"]["dictionary_file"] == str((s.folder / "users.txt").resolve())
    assert config["access_control"] == router_acl("r1", [("A", "a1"), ("B", "b2")])


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("{", "not JSON"),
        ('{"user": "u"}', "`password`"),
        ('{"user": "a:b", "password": "p"}', "`user` must be"),
        ('{"user": "u", "password": "p", "role": 1}', "`role`"),
    ],
)
def test_a_bad_credentials_file_is_one_line_naming_file_and_field(
    tmp_path: Path, text: str, problem: str
) -> None:
    path = tmp_path / "c.json"
    path.write_text(text)
    with pytest.raises(AccessError) as err:
        load_credentials(path)
    assert str(err.value).startswith(f"{path}: ")
    assert problem in str(err.value) and "\n" not in str(err.value)


def test_mutated_credentials_and_router_configs_load_or_fail_in_one_line(tmp_path: Path) -> None:
    import random

    from zenswarm.router import load_overrides

    rng = random.Random(7)
    secrets = write_secrets(tmp_path / "s", RUN, load_scenario(ROOT / "scenarios" / "t1.toml"))
    for loader, source in (
        (load_credentials, secrets.credentials["a1"]),
        (load_overrides, secrets.router_config),
    ):
        original = source.read_bytes()
        for n in range(300):
            data = bytearray(original)
            for _ in range(rng.randint(1, 4)):
                at = rng.randrange(len(data) + 1)
                match rng.randrange(3):
                    case 0:
                        data[at : at + 1] = bytes([rng.randrange(256)])
                    case 1:
                        del data[at:]
                    case _:
                        data[at:at] = rng.choice([b'"', b"{", b"\\", b"\x00", b":", b"\n", b"null", b"1e999"])
            path = tmp_path / f"m{n}.json"
            path.write_bytes(bytes(data))
            problem = ""
            try:
                loader(path)  # type: ignore[operator]
            except AccessError as exc:
                problem = str(exc)
            assert not problem or (problem.startswith(f"{path}: ") and "\n" not in problem), problem


def test_a_service_refuses_another_principals_credentials(tmp_path: Path) -> None:
    import argparse

    from zenswarm.access import auth_from_args

    path = tmp_path / "uav4.json"
    path.write_text('{"user": "uav4", "password": "p"}')
    args = argparse.Namespace(credentials=path, tls=None)
    assert auth_from_args(args, "uav4") == Auth(Credentials("uav4", "p"))
    with pytest.raises(AccessError, match="`user` is 'uav4'; this service is 'uav3'"):
        auth_from_args(args, "uav3")
    assert auth_from_args(argparse.Namespace(credentials=None, tls=None), "uav3") is None


# -- a real router with a generated config ------------------------------------------------------


@pytest.fixture
def secure_router(tmp_path: Path) -> Iterator[tuple[str, dict[str, Credentials], Path]]:
    """A router on a free loopback port with the generated config of t1 (users a1, b2, services),
    run id RUN; yields (endpoint, credentials by user, scenario path)."""
    path = ROOT / "scenarios" / "t1.toml"
    secrets = write_secrets(tmp_path / "secrets", RUN, load_scenario(path))
    endpoint = free_endpoint()
    proc = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.router", "--listen", endpoint, "--auth", str(secrets.router_config)],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_accepting(endpoint, proc)
        yield endpoint, {u: load_credentials(p) for u, p in secrets.credentials.items()}, path
    finally:
        proc.terminate()
        proc.wait(10)


@pytest.mark.zenoh
def test_no_credentials_a_wrong_password_or_an_unknown_user_open_no_session(
    secure_router: tuple[str, dict[str, Credentials], Path],
) -> None:
    from zenswarm.bus import AuthError, Bus

    endpoint, creds, _ = secure_router

    async def attempt(auth: Auth | None) -> str:
        with pytest.raises(AuthError) as err:
            async with Bus(endpoint, auth=auth):
                pass
        return str(err.value)

    async def scenario() -> list[str]:
        async with Bus(endpoint, auth=Auth(creds["a1"])):  # the control: the right password opens one
            pass
        return [
            await attempt(None),
            await attempt(Auth(Credentials("a1", creds["b2"].password))),
            await attempt(Auth(Credentials("mallory", "guess"))),
        ]

    for message, user in zip(asyncio.run(scenario()), ["(none)", "a1", "mallory"], strict=True):
        assert message.startswith(f"the zenoh router at {endpoint} refused the session of user {user} ")


@pytest.mark.zenoh
def test_a_service_with_a_wrong_password_exits_2_with_one_line(
    secure_router: tuple[str, dict[str, Credentials], Path], tmp_path: Path
) -> None:
    endpoint, creds, scenario = secure_router
    bad = tmp_path / "clock.json"
    bad.write_text(msgspec.json.encode(Credentials("clock", creds["a1"].password)).decode())
    clock = [sys.executable, "-m", "zenswarm.sim_clock", "--scenario", str(scenario), "--run-id", RUN]
    result = subprocess.run(
        [*clock, "--connect", endpoint, "--credentials", str(bad)],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr == (
        f"clock: error: the zenoh router at {endpoint} refused the session of user clock "
        "(wrong or unknown user or password, or a missing or untrusted certificate)\n"
    )


@pytest.mark.zenoh
def test_a_uav_publishes_its_own_state_but_not_another_uavs(
    secure_router: tuple[str, dict[str, Credentials], Path],
) -> None:
    from zenswarm.bus import Bus

    endpoint, creds, _ = secure_router
    own, other = keys.state(RUN, "A", "a1"), keys.state(RUN, "B", "b2")
    own_cell, other_cell = keys.state(RUN, "A", "a1", "4_-2"), keys.state(RUN, "B", "b2", "4_-2")
    wrong_swarm = keys.state(RUN, "B", "a1", "4_-2")  # its own id under another swarm's label

    async def scenario() -> list[str]:
        async with Bus(endpoint, auth=Auth(creds["a1"])) as a1, Bus(endpoint, auth=Auth(creds["b2"])) as b2:
            sub = b2.subscribe(keys.all_states(RUN))
            got: list[str] = []
            async with asyncio.timeout(10):  # the subscription is live once the first sample arrives
                while not got:
                    a1.publish(other, b"forged")
                    a1.publish(own, b"genuine")
                    got += [s.key for s in await sub.batch(1.0)]
            for _ in range(3):  # and then some more, in the same order on one session
                for key in (other, other_cell, wrong_swarm, own, own_cell):
                    a1.publish(key, b"genuine" if key in (own, own_cell) else b"forged")
            await asyncio.sleep(0.3)
            return got + [s.key for s in sub.pending()]

    got = asyncio.run(scenario())
    assert other not in got
    assert other_cell not in got
    assert wrong_swarm not in got
    assert own in got
    assert own_cell in got  # (spatial interest: its own state in any cell)


# -- forgeries during a lockstep launch --------------------------------------------------------

FORGERIES = ("state", "tick", "stop", "left")
SCENARIO = """name = "auth-forgery"
dt = 0.1
t_max = 60.0
[params]
avoidance = "paper"
[[swarm]]
label = "A"
uav_type = "fixed_wing"
target = [800.0, 10.0, 0.0]
[[swarm.uav]]
id = "a1"
position = [0.0, 0.0, 0.0]
velocity = [5.0, 0.0, 0.0]
[[swarm.uav]]
id = "a2"
position = [0.0, 20.0, 0.0]
velocity = [5.0, 0.0, 0.0]
[[swarm]]
label = "B"
uav_type = "fixed_wing"
target = [-400.0, 10.0, 0.0]
[[swarm.uav]]
id = "b1"
position = [400.0, 0.0, 0.0]
velocity = [-5.0, 0.0, 0.0]
[[swarm.uav]]
id = "b2"
position = [400.0, 20.0, 0.0]
velocity = [-5.0, 0.0, 0.0]
"""
TICK_TRIES = 20
"""Ticks the forged tick is tried on. It takes only where a UAV gets it before the states of the
tick it closes (n_states = 1: it decides on what it holds), which under SCHED_BATCH on two cores
a run of 600 ticks missed on 5 tries once in a CI run."""
FORGER, VICTIM = "a1", "a2"  # a swarm mate: its flocking reacts to the victim's every state


async def forge(endpoint: str, run_id: str, auth: Auth | None, kinds: tuple[str, ...]) -> tuple[int, int]:
    """As UAV `FORGER` (or anyone, without `auth`): once the run is past tick 5, publish the given
    forgeries, each under the key and sender name the decoder expects. Returns how many were sent
    and the tick they were sent at."""
    from zenswarm.bus import Bus
    from zenswarm.messages import DECODER, SCHEMA_VERSION, Left, Stop, Tick, UavState, encode

    sent = 0
    async with Bus(endpoint, auth=auth) as bus:
        sub = bus.subscribe(f"{keys.run_root(run_id)}/**", remote_only=True)
        victim: UavState | None = None
        while True:
            sample = await sub.next(60)
            msg = DECODER.decode(sample.payload)
            if isinstance(msg, UavState) and msg.sender == VICTIM:
                victim = msg
            if isinstance(msg, Tick) and msg.tick >= 6 and victim is not None and victim.tick == msg.tick - 1:
                break
        k, dt = msg.tick, 0.1
        head = {"v": SCHEMA_VERSION, "run_id": run_id, "seq": 0}
        out: list[tuple[str, object]] = []
        if "state" in kinds:  # the victim's next states, 0.1 m off, before it sends them (first wins)
            for j in (1, 2, 3):
                p = victim.pos
                pos = (p[0] + victim.vel[0] * dt * (j + 1), p[1] + victim.vel[1] * dt * (j + 1) + 0.1, p[2])
                forged = msgspec.structs.replace(victim, tick=k + j, t=(k + j) * dt, pos=pos)
                out.append((keys.state(run_id, victim.swarm, VICTIM), forged))
        if "left" in kinds:
            out.append(
                (
                    keys.control(run_id, "uav", VICTIM),
                    Left(**head, sender=VICTIM, tick=k, t=k * dt, swarm="A", reason="arrived"),
                )  # type: ignore[arg-type]
            )
        if "stop" in kinds:
            out.append(
                (
                    keys.control(run_id, "clock", keys.CLOCK_ID),
                    Stop(**head, sender="clock", tick=k, t=k * dt, reason="t_max"),
                )  # type: ignore[arg-type]
            )
        for key, m in out:
            bus.publish(key, encode(m))  # type: ignore[arg-type]
            sent += 1
        # the next tick as soon as the clock's tick k is out, asking for one state only (so the
        # UAVs decide on stale peers); it races the clock's own tick k+1, so try TICK_TRIES ticks
        now = k
        for _ in range(TICK_TRIES if "tick" in kinds else 0):
            fake = Tick(**head, sender="clock", tick=now + 1, t=(now + 1) * dt, mode="lockstep", n_states=1)  # type: ignore[arg-type]
            bus.publish(keys.tick(run_id), encode(fake))
            sent += 1
            try:
                while not (
                    isinstance(msg := DECODER.decode((await sub.next(3.0)).payload), Tick) and msg.tick > now
                ):
                    pass
            except TimeoutError:  # the clock stalled: the forgery took
                break
            now = msg.tick
        await asyncio.sleep(0.5)
    return sent, k


class Forged(NamedTuple):
    result: subprocess.CompletedProcess[str]
    out: Path
    tick: int  # the run's tick when the forgeries went out
    passwords: list[str]  # every principal's, read from <out>/secrets/ during the run


def launch_and_forge(tmp_path: Path, kinds: tuple[str, ...], *extra: str, patience: float = 150) -> Forged:
    """A lockstep launch of `SCENARIO` forged during flight; interrupted (SIGINT: the launcher
    keeps what was recorded) if it has not ended `patience` s after the forgeries."""
    from tests.test_distributed import launching

    scenario = tmp_path / "auth-forgery.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "run"
    passwords: list[str] = []
    with launching(scenario, out, *extra) as proc:  # type: ignore[arg-type]
        assert proc.stdout is not None
        head = proc.stdout.readline()
        run_id = re.search(r"run id (\S+),", head)[1]  # type: ignore[index]
        endpoint = re.search(r"router (\S+);", proc.stdout.readline())[1]  # type: ignore[index]
        auth = None
        if "--insecure" not in extra:
            secrets = out / "secrets"
            auth = Auth(load_credentials(secrets / f"{FORGER}.json"))
            passwords = [load_credentials(p).password for p in secrets.glob("*.json")]
        sent, tick = asyncio.run(forge(endpoint, run_id, auth, kinds))
        assert sent >= len(kinds) + 2 * ("state" in kinds)
        try:
            stdout, stderr = proc.communicate(timeout=patience)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=60)
    result = subprocess.CompletedProcess(proc.args, proc.returncode, head + stdout, stderr)
    return Forged(result, out, tick, passwords)


def engine_and_flight(out: Path) -> tuple[Trajectory, Trajectory]:
    from zenswarm.analysis.outputs import read_trajectory
    from zenswarm.engine import simulate

    return simulate(load_scenario(out.parent / "auth-forgery.toml")), read_trajectory(out / "trajectory.npz")


@pytest.mark.zenoh
def test_a_uavs_credentials_forge_nothing_during_a_lockstep_launch(tmp_path: Path) -> None:
    from tests.test_distributed import assert_nothing_left, pids_of

    result, out, _, passwords = launch_and_forge(tmp_path, FORGERIES)
    assert result.returncode == 0, result.stderr
    engine, got = engine_and_flight(out)
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    assert np.array_equal(got.velocity, engine.velocity, equal_nan=True)
    rejected = json.loads((out / "metrics.json").read_text())["rejected"]
    assert sum(rejected.values()) == 0, rejected  # dropped at the router: the decoder saw none
    assert not (out / "secrets").exists()  # removed when the run ended
    assert_nothing_left(pids_of(out))
    # no password in anything the run left behind, nor in what it printed
    assert len(passwords) == 4 + len(SERVICES)
    left = [result.stdout, result.stderr] + [
        p.read_text(errors="replace") for p in out.rglob("*") if p.is_file() and p.suffix in (".json", ".log")
    ]
    assert not [pw for pw in passwords for text in left if pw in text]


def recorded_vs_engine(out: Path, engine: Trajectory) -> tuple[set[int], set[int]]:
    """(ticks with a recorded UAV state equal to the engine's, ticks with one that differs): the
    raw states of the recording, which hold what the UAVs flew even where the run stalled."""
    from zenswarm.analysis.recorder import read_log
    from zenswarm.messages import UavState

    same, other = set(), set()
    for m in read_log(out / "states.log").messages:
        if isinstance(m, UavState) and m.tick < engine.steps:
            want = engine.position[m.tick, engine.ids.index(m.sender)]
            (same if np.array_equal(np.array(m.pos), want) else other).add(m.tick)
    return same, other


@pytest.mark.zenoh
@pytest.mark.parametrize("kind", FORGERIES)
def test_without_auth_the_same_forgery_changes_the_flight(tmp_path: Path, kind: str) -> None:
    """A forged state, tick or Left changes what the UAVs fly (stale or false peer states, a
    peer gone) from the forgery on; a forged Stop ends the run there. A forged run may stall
    afterwards, so it is interrupted after a few seconds; its recording is kept."""
    result, out, k, _ = launch_and_forge(tmp_path, (kind,), "--insecure", patience=8)
    assert "WARNING: --insecure: authentication and access control are OFF" in result.stderr
    engine, got = engine_and_flight(out)
    if kind == "stop":
        assert got.steps <= k + 2 < engine.steps, result.stderr
        return
    same, other = recorded_vs_engine(out, engine)
    assert set(range(k)) <= same, result.stderr  # the engine's flight until the forgery ...
    assert other and min(other) >= k, result.stderr  # ... and another one from there on


# -- TLS and mutual TLS --------------------------------------------------------------------------


@pytest.mark.zenoh
def test_over_mutual_tls_a_client_needs_a_certificate_of_the_runs_ca(tmp_path: Path) -> None:
    from zenswarm.access import tls_files
    from zenswarm.bus import AuthError, Bus
    from zenswarm.launch.certs import make_certs

    scenario = load_scenario(ROOT / "scenarios" / "t1.toml")
    certs, other = tmp_path / "certs", tmp_path / "other"
    make_certs(certs, ["localhost", "127.0.0.1"], principals(scenario.ids))
    make_certs(other, ["localhost", "127.0.0.1"], ["a1"])
    secrets = write_secrets(tmp_path / "secrets", RUN, scenario, tls_dir=certs)
    endpoint = free_endpoint().replace("tcp/", "tls/")
    proc = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.router", "--listen", endpoint, "--auth", str(secrets.router_config)],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    creds = load_credentials(secrets.credentials["a1"])
    ours = tls_files(certs, "a1")

    async def opens(auth: Auth, at: str = endpoint) -> bool:
        try:
            async with Bus(at, auth=auth):
                return True
        except AuthError:
            return False

    async def scenario_() -> list[bool]:
        return [
            await opens(Auth(creds, ours)),
            await opens(Auth(creds, ours), endpoint.replace("127.0.0.1", "localhost")),
            await opens(
                Auth(creds, msgspec.structs.replace(ours, cert=ours.ca, key=ours.key))
            ),  # not its cert
            await opens(Auth(creds, tls_files(other, "a1"))),  # another CA's certificate
            await opens(Auth(Credentials("a1", "wrong"), ours)),  # usrpwd still applies inside TLS
        ]

    try:
        wait_accepting(endpoint.replace("tls/", "tcp/"), proc)
        assert asyncio.run(scenario_()) == [True, True, False, False, False]
    finally:
        proc.terminate()
        proc.wait(10)


@pytest.mark.zenoh
def test_a_lockstep_launch_over_mutual_tls_equals_the_engine(tmp_path: Path) -> None:
    from tests.test_distributed import run_launch
    from zenswarm.analysis.outputs import read_trajectory
    from zenswarm.engine import simulate

    path = ROOT / "scenarios" / "t1.toml"
    certs = tmp_path / "certs"
    made = subprocess.run(
        [sys.executable, "-m", "zenswarm.cli", "certs", str(certs), "--scenario", str(path)],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert made.returncode == 0, made.stderr
    result = run_launch(path, tmp_path / "run", "--tls", str(certs))
    assert result.returncode == 0, result.stderr
    assert re.search(r"router tls/127\.0\.0\.1:\d+;", result.stdout)
    got = read_trajectory(tmp_path / "run" / "trajectory.npz")
    assert np.array_equal(got.position, simulate(load_scenario(path)).position, equal_nan=True)


# -- flags ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "problem"),
    [
        (["--connect", "tcp/127.0.0.1:7447"], "--connect needs --secrets DIR"),
        (["--insecure", "--tls", "."], "--insecure turns authentication off"),
        (["--secrets", "."], "--secrets is for --connect"),
        (
            ["--connect", "tcp/127.0.0.1:7447", "--secrets", ".", "--session", "per-process"],
            "--session per-process with --connect needs --insecure",
        ),
        (["--tls", "."], "--listen: expected tls/HOST:PORT"),
    ],
)
def test_security_flags_that_do_not_fit_are_one_line_and_exit_2(
    flags: list[str], problem: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from zenswarm.cli import main

    listen = ["--listen", "tcp/127.0.0.1:7447"] if "--tls" in flags and "--insecure" not in flags else []
    args = ["launch", str(ROOT / "scenarios" / "t1.toml"), "--out", str(tmp_path), *flags, *listen]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert problem in err and err.count("\n") == 1, err


def test_the_router_needs_auth_or_insecure(capsys: pytest.CaptureFixture[str]) -> None:
    from zenswarm.router import main

    assert main(["--listen", "tcp/127.0.0.1:1"]) == 2
    assert "give --auth FILE" in capsys.readouterr().err


def test_only_a_plain_non_loopback_endpoint_is_warned_about() -> None:
    from zenswarm.access import exposure_warning

    for quiet in ("tcp/127.0.0.1:7447", "tcp/localhost:1", "tcp/[::1]:7447", "tls/0.0.0.0:7447"):
        assert exposure_warning(quiet) is None, quiet
    for loud in ("tcp/0.0.0.0:7447", "tcp/10.0.0.2:7447", "tcp/router:7447", "tcp/[::]:7447"):
        assert "without TLS" in (exposure_warning(loud) or ""), loud


@pytest.mark.zenoh
def test_a_launch_on_a_router_started_from_zenswarm_credentials_equals_the_engine(tmp_path: Path) -> None:
    """The hand-made deployment (docker compose): credentials, a router with them, launch --connect."""
    from tests.test_distributed import run_launch
    from zenswarm.analysis.outputs import read_trajectory
    from zenswarm.engine import simulate

    path, secrets = ROOT / "scenarios" / "t1.toml", tmp_path / "secrets"
    cli = [sys.executable, "-m", "zenswarm.cli"]
    made = subprocess.run(
        [*cli, "credentials", str(path), "--run-id", "hand-made", "--out", str(secrets)],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert made.returncode == 0, made.stderr
    endpoint = free_endpoint()
    router = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "zenswarm.router",
            "--listen",
            endpoint,
            "--auth",
            str(secrets / "router.json5"),
        ],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_accepting(endpoint, router)
        args = ["--connect", endpoint, "--secrets", str(secrets), "--run-id", "hand-made"]
        result = run_launch(path, tmp_path / "run", *args)
    finally:
        router.terminate()
        router.wait(10)
    assert result.returncode == 0, result.stderr
    got = read_trajectory(tmp_path / "run" / "trajectory.npz")
    assert np.array_equal(got.position, simulate(load_scenario(path)).position, equal_nan=True)
    assert secrets.is_dir()  # not the launcher's to remove
