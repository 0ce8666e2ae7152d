"""Several hosts without Docker: one zenoh router per host, meshed as a star (Linux namespaces).

Three hosts on one switch (`tests/netns.py`): host 1 runs the hub router, the clock and the
recorder; hosts 2 and 3 each run a leaf router (listening on their loopback only, linked to the
hub as the router principal) and some of paper-4's UAVs, which talk to their local router only.
Credentials from `zenswarm credentials --mesh`, one router.json5 for all three routers.

* lockstep over the mesh equals `simulate` bit for bit;
* `credentials --mesh` makes one router config for all routers (tested without namespaces);
* the ACL holds across the mesh: a UAV's credentials on one host forge nothing seen on another;
* host 3's link cut mid-run: the clock names the UAVs it lost in one line and exits 1 within a
  bounded time, the UAVs on host 3 stop on their own, and the recording is readable.
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from tests.helpers import with_t_max
from tests.netns import Lan, unavailable
from zenswarm import keys
from zenswarm.access import ROUTER_USER, hub_zid_of, mesh_acl, router_acl
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.analysis.recorder import read_log
from zenswarm.engine import simulate
from zenswarm.messages import UavState
from zenswarm.scenario import load_scenario

netns = pytest.mark.skipif(unavailable() is not None, reason=unavailable() or "")

PORT = 7447
LOCAL = f"tcp/127.0.0.1:{PORT}"
CLI = [sys.executable, "-m", "zenswarm.cli"]
RUN = "mesh"
SPLIT = {2: ["uav1", "uav2", "uav3", "uav4", "uav5"], 3: ["uav6", "uav7", "uav8", "uav9"]}
"""Which of paper-4's UAVs fly on which host."""
LOST = r"clock: UAV (\w+) lost at tick (\d+) \(liveliness token gone\)"
DETECT_S = 30.0
"""A host cut off is named within this [s]: zenoh's lease (10 s) + the clock's grace per UAV."""


class Hosts:
    """The services of a three-host run on `lan`, started in its namespaces; all stopped at exit."""

    def __init__(
        self,
        lan: Lan,
        scenario: Path,
        secrets: Path,
        out: Path,
        split: dict[int, list[str]] = SPLIT,
        certs: Path | None = None,
    ) -> None:
        self.lan, self.scenario, self.secrets, self.out = lan, scenario, secrets, out
        self.split, self.certs = split, certs  # certs: every link over mutual TLS
        self.procs: dict[str, subprocess.Popen[str]] = {}
        (out / "logs").mkdir(parents=True, exist_ok=True)
        proto = "tcp" if certs is None else "tls"
        self.hub, self.local = f"{proto}/{lan.addr(1)}:{PORT}", f"{proto}/127.0.0.1:{PORT}"

    def start(self, host: int, name: str, module: str, *args: str) -> subprocess.Popen[str]:
        log = open(self.out / "logs" / f"{name}.log", "w")  # noqa: SIM115 (closed with the process)
        proc = subprocess.Popen(
            [*self.lan.exec(host), sys.executable, "-m", module, *args],
            env=child_env(),
            stdout=log,
            stderr=subprocess.STDOUT,
            text=True,
        )
        log.close()
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.out / "logs" / f"{name}.log").read_text(errors="replace")

    def start_routers(self, config: Path, leaf_config: Path | None = None) -> None:
        """The hub on host 1, a leaf on every other host (with `leaf_config`, default `config`);
        returns once all three listen."""
        self.start(1, "router-1", "zenswarm.router", "--listen", self.hub, "--auth", str(config))
        leaf = ["--connect", self.hub, "--auth", str(leaf_config or config)]
        for host in (2, 3):
            self.start(host, f"router-{host}", "zenswarm.router", "--listen", self.local, *leaf)
        for host in (1, 2, 3):
            self.lan.wait_listening(host, PORT)

    def creds(self, who: str) -> list[str]:
        tls = [] if self.certs is None else ["--tls", str(self.certs)]
        return ["--credentials", str(self.secrets / f"{who}.json"), *tls]

    def start_all(self) -> None:
        """Routers, then the recorder and the clock on host 1 (at the hub), then the UAVs of
        `split` on their hosts (each at its local router), as a user would by hand."""
        self.start_routers(self.secrets / "router.json5")
        common = ["--scenario", str(self.scenario), "--run-id", RUN]
        at_hub = [*common, "--connect", self.hub]
        out = ["--out", str(self.out), "--no-plots"]
        self.start(1, "recorder", "zenswarm.analysis", "record", *at_hub, *out, *self.creds("recorder"))
        self.start(
            1, "clock", "zenswarm.sim_clock", *at_hub, "--wait-for", "recorder/recorder", *self.creds("clock")
        )
        for host, uavs in self.split.items():
            for u in uavs:
                self.start(
                    host,
                    u,
                    "zenswarm.agents",
                    *common,
                    "--connect",
                    self.local,
                    "--uav-id",
                    u,
                    *self.creds(u),
                )

    def wait(self, names: list[str], timeout: float) -> dict[str, int]:
        deadline = time.monotonic() + timeout
        codes = {}
        for name in names:
            try:
                codes[name] = self.procs[name].wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pytest.fail(f"{name} still running after {timeout:.0f} s:\n{self.log(name)[-2000:]}")
        return codes

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs.values():
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def credentials(scenario: Path, out: Path, *, mesh: bool = True, certs: Path | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    secrets = out / "secrets"
    made = subprocess.run(
        [*CLI, "credentials", str(scenario), "--run-id", RUN, "--out", str(secrets), *["--mesh"] * mesh]
        + ([] if certs is None else ["--tls", str(certs)]),
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert made.returncode == 0, made.stderr
    return secrets


@contextlib.contextmanager
def three_hosts(scenario: Path, tmp_path: Path) -> Iterator[Hosts]:
    with Lan(3) as lan:
        hosts = Hosts(lan, scenario, credentials(scenario, tmp_path), tmp_path / "run")
        try:
            hosts.start_all()
            yield hosts
        finally:
            hosts.stop()


@pytest.mark.zenoh
@pytest.mark.slow
@netns
def test_a_lockstep_run_over_three_hosts_equals_the_engine(tmp_path: Path) -> None:
    scenario = ROOT / "scenarios" / "paper-4.toml"
    started = time.monotonic()
    with three_hosts(scenario, tmp_path) as hosts:
        uavs = [u for group in SPLIT.values() for u in group]
        codes = hosts.wait(["clock", "recorder", *uavs], timeout=240)
        wall = time.monotonic() - started
        assert codes == dict.fromkeys(codes, 0), {n: hosts.log(n)[-500:] for n, c in codes.items() if c}
    got = read_trajectory(hosts.out / "trajectory.npz")
    engine = simulate(load_scenario(scenario))
    assert got.ids == engine.ids
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    assert np.array_equal(got.velocity, engine.velocity, equal_nan=True)
    assert got.arrival_time == engine.arrival_time
    assert "lost: none" in hosts.log("clock")
    print(f"three hosts, paper-4 lockstep: {wall:.1f} s wall")


@pytest.mark.zenoh
@pytest.mark.slow
@netns
def test_over_mutual_tls_the_routers_prove_themselves_and_the_run_equals_the_engine(tmp_path: Path) -> None:
    scenario = ROOT / "scenarios" / "t1.toml"
    with Lan(3) as lan:
        certs = tmp_path / "certs"
        made = subprocess.run(
            [*CLI, "certs", str(certs), "--scenario", str(scenario), "--hosts", f"{lan.addr(1)},127.0.0.1"],
            env=child_env(),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert made.returncode == 0, made.stderr
        secrets = credentials(scenario, tmp_path, certs=certs)
        subjects = json.loads((secrets / "router.json5").read_text())["access_control"]["subjects"]
        for subject in (s for s in subjects if s["id"] in ("routers", "hub")):
            assert subject["cert_common_names"] == [ROUTER_USER], subject
        hosts = Hosts(lan, scenario, secrets, tmp_path / "run", {2: ["a1"], 3: ["b2"]}, certs)
        try:
            hosts.start_all()
            codes = hosts.wait(["clock", "recorder", "a1", "b2"], timeout=240)
        finally:
            hosts.stop()
    assert codes == dict.fromkeys(codes, 0), {n: hosts.log(n)[-500:] for n, c in codes.items() if c}
    got = read_trajectory(hosts.out / "trajectory.npz")
    assert np.array_equal(got.position, simulate(load_scenario(scenario)).position, equal_nan=True)


@pytest.mark.zenoh
@pytest.mark.slow
@netns
def test_a_host_cut_off_mid_run_is_named_and_the_run_stops(tmp_path: Path) -> None:
    scenario = with_t_max(ROOT / "scenarios" / "paper-4.toml", 60.0, tmp_path)
    with three_hosts(scenario, tmp_path) as hosts:
        log = hosts.out / "states.log"
        deadline = time.monotonic() + 120
        while recorded_tick(log) < 50:
            assert time.monotonic() < deadline, hosts.log("clock")
            assert hosts.procs["clock"].poll() is None, hosts.log("clock")
            time.sleep(0.1)  # polling the recording's growth
        hosts.lan.cut(3)
        cut_at = time.monotonic()
        while len(re.findall(LOST, hosts.log("clock"))) < len(SPLIT[3]):  # polling the clock's log
            assert time.monotonic() - cut_at < DETECT_S, hosts.log("clock")
            time.sleep(0.1)
        detected = time.monotonic() - cut_at
        codes = hosts.wait(["clock", *SPLIT[3]], timeout=120)
        clock_done = time.monotonic() - cut_at
        recorder = hosts.wait(["recorder"], timeout=60)["recorder"]
        for u in SPLIT[2]:  # the run went on without host 3: these arrive or stop with the clock
            assert hosts.wait([u], timeout=30)[u] == 0, hosts.log(u)
    clock = hosts.log("clock")
    assert codes["clock"] == 1, clock
    lost = re.findall(LOST, clock)
    assert sorted(u for u, _ in lost) == SPLIT[3], clock
    summary = re.search(r"lost: (.*?); ", clock)
    assert summary is not None, clock
    assert sorted(re.findall(r"(uav\d+) \(tick \d+\)", summary.group(1))) == SPLIT[3], clock
    for u in SPLIT[3]:  # cut off from the clock, each stops on its own with one line
        assert codes[u] == 1, hosts.log(u)
        assert re.search(r"uav \w+: error: the clock is gone", hosts.log(u)), hosts.log(u)
    assert recorder == 0, hosts.log("recorder")
    contents = read_log(log)
    assert contents.losses == [] and contents.header is not None
    ticks = {
        u: max(m.tick for m in contents.messages if isinstance(m, UavState) and m.sender == u)
        for u in SPLIT[3]
    }
    assert min(ticks.values()) >= 50
    print(
        f"cut of host 3: its UAVs named {detected:.1f} s after, clock done after {clock_done:.1f} s; {lost}"
    )


def recorded_tick(log: Path) -> int:
    try:
        contents = read_log(log)
    except (OSError, ValueError):
        return -1
    return max((m.tick for m in contents.messages if isinstance(m, UavState)), default=-1)


def probe_routers(lan: Lan, secrets: Path, leaf_config: Path, out: Path) -> dict[int, list[str]]:
    """Hub on host 1, leaves on hosts 2 and 3 (with `leaf_config`); a subscriber on hosts 1 and 3
    (recorder's credentials); on host 2 uav1's credentials put, round after round, on uav9's state
    key, the clock's tick key, its own state key and last its own stats key. Returns the keys each
    subscriber received until it saw that last key (a link keeps order: what was put before it
    had its chance) or its time ran out."""
    hosts = Hosts(lan, ROOT / "scenarios" / "paper-4.toml", secrets, out)
    puts = [
        keys.state(RUN, "C", "uav9"),
        keys.tick(RUN),
        keys.state(RUN, "A", "uav1"),
        keys.stats(RUN, "uav1"),
    ]
    probe = [sys.executable, "-m", "tests.mesh_probe"]
    try:
        hosts.start_routers(secrets / "router.json5", leaf_config)
        rec, root = str(secrets / "recorder.json"), f"{keys.run_root(RUN)}/**"
        subs = {
            h: subprocess.Popen(
                [*lan.exec(h), *probe, "sub", ep, rec, root, "25", puts[-1]],
                env=child_env(),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for h, ep in ((1, hosts.hub), (3, LOCAL))
        }
        for p in subs.values():
            assert p.stdout is not None
            assert p.stdout.readline().strip() == "ready", p.communicate(timeout=30)
        pub = subprocess.run(
            [*lan.exec(2), *probe, "pub", LOCAL, str(secrets / "uav1.json"), "10", *puts],
            env=child_env(),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert pub.returncode == 0, pub.stderr
        return {h: p.communicate(timeout=60)[0].split() for h, p in subs.items()}
    finally:
        hosts.stop()


@pytest.mark.zenoh
@pytest.mark.slow
@netns
def test_the_acl_holds_across_the_mesh_and_the_leaves_trust_only_the_hub(tmp_path: Path) -> None:
    scenario = ROOT / "scenarios" / "paper-4.toml"
    secrets = credentials(scenario, tmp_path)
    own = keys.state(RUN, "A", "uav1")
    with Lan(3) as lan:
        got = probe_routers(lan, secrets, secrets / "router.json5", tmp_path / "mesh")
        # control: leaves that know the hub by another id drop everything that crosses their link
        config = json.loads((secrets / "router.json5").read_text())
        hub = next(s for s in config["access_control"]["subjects"] if s["id"] == "hub")
        hub["zids"] = ["b" + hub["zids"][0][1:]]
        blind = tmp_path / "blind.json5"
        blind.write_text(json.dumps(config))
        control = probe_routers(lan, secrets, blind, tmp_path / "control")
    mine = sorted([own, keys.stats(RUN, "uav1")])
    assert got == {1: mine, 3: mine}  # uav1's own keys crossed both links; no forgery did
    assert control == {1: [], 3: []}


def test_credentials_mesh_gives_every_router_the_router_principal_and_the_hub_id(tmp_path: Path) -> None:
    secrets = credentials(ROOT / "scenarios" / "t1.toml", tmp_path)
    config = json.loads((secrets / "router.json5").read_text())
    usrpwd = config["transport"]["auth"]["usrpwd"]
    assert usrpwd["user"] == ROUTER_USER and len(usrpwd["password"]) >= 40
    assert f"{ROUTER_USER}:{usrpwd['password']}" in (secrets / "users.txt").read_text().splitlines()
    assert not (secrets / f"{ROUTER_USER}.json").exists()  # no service runs as the router
    acl = config["access_control"]
    zid = hub_zid_of(config)
    assert zid is not None and re.fullmatch(r"[1-9a-f][0-9a-f]{31}", zid)
    assert acl == mesh_acl(
        router_acl(RUN, [(u.swarm, u.id) for u in load_scenario(ROOT / "scenarios" / "t1.toml").uavs]),
        RUN,
        zid,
    )
    relay = next(r for r in acl["rules"] if r["id"] == "relay")
    assert relay["flows"] == ["ingress"] and relay["key_exprs"] == [f"{keys.run_root(RUN)}/**"]
    assert {"rules": ["relay", "deliver"], "subjects": ["routers", "hub"]} in acl["policies"]
    plain = json.loads(
        (
            credentials(ROOT / "scenarios" / "t1.toml", tmp_path / "plain", mesh=False) / "router.json5"
        ).read_text()
    )
    assert hub_zid_of(plain) is None and "user" not in plain["transport"]["auth"]["usrpwd"]


def test_a_router_told_to_connect_with_a_config_without_a_mesh_exits_2_in_one_line(tmp_path: Path) -> None:
    secrets = credentials(ROOT / "scenarios" / "t1.toml", tmp_path, mesh=False)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "zenswarm.router",
            "--auth",
            str(secrets / "router.json5"),
            "--connect",
            "tcp/x:1",
        ],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert re.fullmatch(
        r"router: error: \S+router.json5: no mesh in it \(--connect needs .*\)\n", done.stderr
    )
