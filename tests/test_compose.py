"""docker/: the containerised deployment.

* docker/service.py: a replica's UAV from its container name, the PTR query and its reply (what
  the embedded DNS answers), the fresh run id, and the setup role's secrets (one volume per kind
  of service, owner-only, fresh on every `up`);
* the real thing (marker `docker`, as root): scripts/compose-test builds the image offline, flies
  paper-4 with `--scale uav=9` in lockstep, compares the recording with `zenswarm simulate`, kills
  a replica in a second flight, and tears everything down.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import struct
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import ROOT
from zenswarm import keys
from zenswarm.bounds import name_problem
from zenswarm.scenario import load_scenario


def _load_service() -> ModuleType:
    spec = importlib.util.spec_from_file_location("compose_service", ROOT / "docker" / "service.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


service = _load_service()


@pytest.mark.parametrize(
    ("name", "n"),
    [("zs_uav_3", 3), ("zs-uav-12.zs_swarm", 12), ("my_project-uav-1.my_project_swarm.", 1)],
)
def test_the_replica_number_is_the_tail_of_the_container_name(name: str, n: int):
    assert service.replica_number(name) == n


@pytest.mark.parametrize("name", ["uav", "zs_uav_0", "zs_uav_run_1a2b3c", "5f3e2a1b9c0d"])
def test_a_name_without_a_replica_number_is_refused(name: str):
    with pytest.raises(service.SetupError, match="replica number"):
        service.replica_number(name)


def test_replica_n_flies_the_nth_uav_in_canonical_order():
    ids = load_scenario(ROOT / "scenarios" / "paper-4.toml").ids
    assert [service.uav_of_replica(n, ids) for n in range(1, 10)] == [f"uav{i}" for i in range(1, 10)]
    assert service.uav_of_replica(2, ["uav1", "uav2", "uav10"]) == "uav2"
    with pytest.raises(service.SetupError, match="scale uav to 9"):
        service.uav_of_replica(10, ids)


def _reply(query: bytes, *names: str, flags: int = 0x8180) -> bytes:
    """A reply to `query` with one PTR answer per name, each owner a pointer to the question."""
    head = struct.pack("!6H", struct.unpack("!H", query[:2])[0], flags, 1, len(names), 0, 0)
    out = head + query[12:]
    for name in names:
        rdata = b"".join(bytes([len(p)]) + p.encode() for p in name.split(".")) + b"\0"
        out += struct.pack("!HHHIH", 0xC00C, 12, 1, 600, len(rdata)) + rdata
    return out


def test_a_ptr_query_asks_for_the_reversed_address():
    q = service.ptr_query("172.18.0.5", 0x1234)
    assert q[:2] == b"\x12\x34"
    assert b"\x015\x010\x0218\x03172\x07in-addr\x04arpa\x00" in q
    assert q.endswith(struct.pack("!2H", 12, 1))


def test_the_ptr_names_of_a_reply():
    q = service.ptr_query("172.18.0.5", 7)
    assert service.ptr_names(_reply(q, "zs_uav_3.zs_swarm"), 7) == ["zs_uav_3.zs_swarm"]
    assert service.ptr_names(_reply(q), 7) == []


@pytest.mark.parametrize(
    ("reply", "problem"),
    [
        (lambda q: _reply(q, "a.b")[:5], "short"),
        (lambda q: struct.pack("!H", 8) + _reply(q, "a.b")[2:], "not the reply"),
        (lambda q: _reply(q, flags=0x8183), "error code 3"),
        # a question name that points at itself
        (lambda q: struct.pack("!6H", 7, 0x8180, 1, 0, 0, 0) + b"\xc0\x0c", "loop"),
    ],
)
def test_a_bad_reply_is_refused(reply, problem: str):
    with pytest.raises(ValueError, match=problem):
        service.ptr_names(reply(service.ptr_query("10.0.0.1", 7)), 7)


def test_a_fresh_run_id_is_a_valid_run_id():
    now = datetime(2026, 12, 17, 18, 0, 5, tzinfo=UTC)
    rid = service.fresh_run_id("paper-4-three-swarms", now, "a1b2c3")
    assert rid == "paper-4-three-swarms-20261217T180005Z-a1b2c3"
    long = service.fresh_run_id("x" * 64, now, "a1b2c3")
    assert len(long) == 64 and long.endswith("-20261217T180005Z-a1b2c3")
    for r in (rid, long):
        assert name_problem(r) is None
        keys.state(r, "A", "uav1")  # raises if the id cannot be a key chunk
    assert service.fresh_run_id("paper-4", now, "000001") != service.fresh_run_id("paper-4", now, "000002")


@pytest.fixture
def volumes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The setup role's mount points as folders under `tmp_path`."""
    for kind in service.KINDS:
        (tmp_path / "volumes" / kind).mkdir(parents=True)
    (tmp_path / "run-info").mkdir()
    monkeypatch.setattr(service, "VOLUMES", tmp_path / "volumes")
    monkeypatch.setattr(service, "RUN_INFO", tmp_path / "run-info")
    monkeypatch.setattr(service, "STAGING", tmp_path / "staging")
    return tmp_path


def test_setup_gives_each_kind_of_service_only_its_own_secrets(volumes: Path):
    scenario = ROOT / "scenarios" / "paper-4.toml"
    assert service.setup(scenario) == 0
    files = {kind: sorted(p.name for p in (volumes / "volumes" / kind).iterdir()) for kind in service.KINDS}
    assert files == {
        "router": ["router.json5", "users.txt"],
        "clock": ["clock.json"],
        "recorder": ["recorder.json"],
        "uav": [f"uav{i}.json" for i in range(1, 10)],
    }
    for path in (volumes / "volumes").rglob("*"):
        assert path.is_dir() or path.stat().st_mode & 0o777 == 0o600, path
    rid = (volumes / "run-info" / "run-id").read_text().strip()
    assert rid.startswith("paper-4-three-swarms-")
    router = json.loads((volumes / "volumes" / "router" / "router.json5").read_text())
    assert rid in json.dumps(router["access_control"])  # the ACL pins this run
    assert "/secrets/users.txt" in json.dumps(router)  # the dictionary where the router mounts it
    assert not (volumes / "staging").exists()


def test_a_second_setup_is_a_fresh_run(volumes: Path):
    scenario = ROOT / "scenarios" / "paper-4.toml"
    service.setup(scenario)
    first = (volumes / "run-info" / "run-id").read_text()
    password = (volumes / "volumes" / "uav" / "uav1.json").read_bytes()
    (volumes / "run-info" / "done").write_text(json.dumps({"run_id": first.strip(), "exit_code": 0}))
    (volumes / "volumes" / "uav" / "uav10.json").write_text("{}")  # another scenario's leftover
    service.setup(scenario)
    assert (volumes / "run-info" / "run-id").read_text() != first
    assert (volumes / "volumes" / "uav" / "uav1.json").read_bytes() != password
    assert not (volumes / "run-info" / "done").exists()  # the router must not stop the new run at once
    assert not (volumes / "volumes" / "uav" / "uav10.json").exists()


def _can_run_compose_test() -> str | None:
    """Why scripts/compose-test cannot run here, or None."""
    if os.geteuid() != 0:
        return "scripts/compose-test needs root (apt-get, dockerd, iptables)"
    tools = ("dockerd", "docker-compose", "mmdebstrap")
    if shutil.which("apt-get") is None and not all(shutil.which(t) for t in tools):
        return f"no apt-get to install {', '.join(t for t in tools if shutil.which(t) is None)}"
    return None


@pytest.mark.docker
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_compose_flies_paper_4_in_containers_equal_to_the_engine():
    reason = _can_run_compose_test()
    if reason is not None:
        pytest.skip(reason)
    result = subprocess.run(
        ["bash", str(ROOT / "scripts" / "compose-test")], capture_output=True, text=True, timeout=1700
    )
    out = result.stdout
    print(out)
    assert result.returncode == 0, out + result.stderr
    delta = re.search(r"max \|Δ position\| = (\S+) m \(1550 samples, 9 UAVs\)", out)
    assert delta, out
    assert float(delta.group(1)) <= 1e-9
    assert "9 replicas flew uav1 uav2 uav3 uav4 uav5 uav6 uav7 uav8 uav9" in out
    assert "a second up: fresh run id" in out
    assert re.search(r"docker kill of replica 5 mid-flight: clock: lost: uav5 \(tick \d+\);", out), out
    assert "zenswarm evaluate --scenes paper runs in the image" in out
    assert "compose-test: OK" in out.splitlines()
