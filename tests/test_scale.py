"""Scale: spatial interest (cells), several UAV agents per process, the large-airspace generator.

* the cell geometry covers every in-range position, and re-subscribes only after the margin;
* the clock counts each tick's states by cell;
* in-memory agents with spatial interest (each UAV hears only the cells it subscribed to) equal
  the engine bit for bit under a communication range, and a too-small interest does not;
* for real: a lockstep launch with `--interest spatial` equals the engine with that range, its
  UAVs hear fewer states than all-to-all; `--per-process K` hosts K agents per OS process and a
  killed process is named with every UAV it took.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, child_env, free_endpoint, wait_accepting
from tests.test_distributed import recorded_ticks
from zenswarm.agents.memory import fly_in_memory
from zenswarm.cells import Interest, cell_of, cells_within, interest_for
from zenswarm.comm import CommParams
from zenswarm.engine import simulate
from zenswarm.scenario import load_scenario
from zenswarm.sim_clock.clock import Lockstep

PAPER4 = ROOT / "scenarios" / "paper-4.toml"


def test_a_cell_holds_its_points_and_negative_coordinates_round_down() -> None:
    assert cell_of(0.0, 0.0, 100.0) == "0_0"
    assert cell_of(99.9, 100.0, 100.0) == "0_1"
    assert cell_of(-0.1, -250.0, 100.0) == "-1_-3"


@pytest.mark.parametrize("size", [30.0, 100.0, 250.0])
def test_the_cells_within_a_radius_cover_every_point_within_it_and_no_cell_beyond(size: float) -> None:
    rng = np.random.default_rng(7)
    for x, y in rng.uniform(-1000, 1000, (20, 2)):
        got = cells_within(x, y, 150.0, size)
        for a in rng.uniform(0, 2 * math.pi, 200):
            r = 150.0 * math.sqrt(rng.uniform())
            assert cell_of(x + r * math.cos(a), y + r * math.sin(a), size) in got
        for cell in got:  # each named cell has a point within the radius
            ix, iy = map(int, cell.split("_"))
            dx = max(ix * size - x, 0.0, x - (ix + 1) * size)
            dy = max(iy * size - y, 0.0, y - (iy + 1) * size)
            assert dx * dx + dy * dy <= 150.0**2


def test_interest_resubscribes_only_after_flying_the_margin_and_always_covers_the_next_tick() -> None:
    it = Interest(range=100.0, step=1.0, margin=20.0, size=50.0)
    added, removed = it.update(0.0, 0.0)
    assert added == cells_within(0.0, 0.0, 120.0, 50.0) and removed == frozenset()
    changed_at = []
    for x in np.arange(1.0, 200.0, 1.0):
        if it.update(x, 0.3 * x)[0]:
            changed_at.append(x)
        assert cells_within(x + 1.0, 0.3 * x, 100.0, 50.0) <= it.cells  # the next tick's needs
    gaps = np.diff([0.0, *changed_at]) * math.hypot(1.0, 0.3)
    assert len(changed_at) >= 2 and gaps.min() >= 19.0  # not before (margin − step) flown


def test_interest_needs_a_range_and_a_margin_of_at_least_one_tick() -> None:
    with pytest.raises(ValueError, match="communication range"):
        interest_for(None, 7.5, 0.1)
    with pytest.raises(ValueError, match="less than one tick"):
        interest_for(100.0, 7.5, 0.1, margin=0.5)
    it = interest_for(200.0, 7.5, 0.1)
    assert (it.size, it.margin, it.step) == (200.0, 20.0, 0.75)


def test_the_lockstep_clock_counts_each_ticks_states_by_cell() -> None:
    c = Lockstep(["a", "b", "c"], total=10)
    c.on_state("a", 0, "0_0")
    c.on_state("b", 0, "0_0")
    c.on_state("c", 0, "5_-1")
    adv = c.poll()
    assert adv is not None and not hasattr(adv, "reason")
    assert adv.cells == {"0_0": 2, "5_-1": 1}  # type: ignore[union-attr]
    c.on_state("a", 1, "1_0")
    c.on_left("b", 1)
    c.on_state("c", 1, "5_-1")
    assert c.poll().cells == {"1_0": 1, "5_-1": 1}  # type: ignore[union-attr]


@pytest.mark.parametrize(("range_m", "size"), [(100.0, 40.0), (100.0, 100.0), (60.0, 150.0)])
def test_in_memory_agents_with_spatial_interest_equal_the_engine(range_m: float, size: float) -> None:
    scenario = load_scenario(PAPER4).with_comm(CommParams(range=range_m), 0)
    engine = simulate(scenario)
    unlimited = simulate(load_scenario(PAPER4))
    assert unlimited.position.shape != engine.position.shape or not np.array_equal(
        unlimited.position, engine.position, equal_nan=True
    )  # the range matters here
    got = fly_in_memory(scenario, interest=lambda: interest_for(range_m, 7.5, 0.1, size=size))
    assert np.array_equal(got, engine.position, equal_nan=True)


def test_an_interest_narrower_than_the_range_changes_the_flight() -> None:
    """The equality above is no accident of the scenario: hearing less than the range flies otherwise."""
    scenario = load_scenario(PAPER4).with_comm(CommParams(range=100.0), 0)
    engine = simulate(scenario)
    got = fly_in_memory(scenario, interest=lambda: Interest(range=30.0, step=0.75, margin=0.75, size=20.0))
    assert got.shape != engine.position.shape or not np.array_equal(got, engine.position, equal_nan=True)


# -- for real: router, clock, recorder, UAV processes -------------------------------------------


def _launch(
    out: Path, *extra: str, scenario: Path = PAPER4, timeout: float = 240
) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable,
        "-m",
        "zenswarm.cli",
        "launch",
        str(scenario),
        "--out",
        str(out),
        "--no-plots",
        *extra,
    ]
    return subprocess.run(cmd, env=child_env(), capture_output=True, text=True, timeout=timeout)


def _heard(out: Path) -> dict[str, int]:
    got = {}
    for log in (out / "logs").glob("uav*.log"):
        for m in re.finditer(r"uav (\S+): arrived .*? peer states heard (\d+)", log.read_text()):
            got[m.group(1)] = int(m.group(2))
    return got


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_spatial_lockstep_launch_equals_the_engine_under_the_range(tmp_path: Path) -> None:
    from zenswarm.analysis.outputs import read_trajectory

    result = _launch(tmp_path, "--range", "100", "--interest", "spatial", "--cell-size", "50")
    assert result.returncode == 0, result.stderr
    engine = simulate(load_scenario(PAPER4).with_comm(CommParams(range=100.0), 0))
    got = read_trajectory(tmp_path / "trajectory.npz")
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    heard = _heard(tmp_path)
    assert len(heard) == 9
    ticks = engine.position.shape[0]
    assert max(heard.values()) < 0.7 * 8 * ticks  # all-to-all: 8 peers' states every tick


@pytest.mark.zenoh
def test_spatial_interest_without_a_range_is_bad_input(tmp_path: Path) -> None:
    result = _launch(tmp_path, "--interest", "spatial")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        "zenswarm: error: --interest spatial: spatial interest needs a communication range"
        " ([comm] range or --range)"
    )


@pytest.mark.zenoh
@pytest.mark.slow
def test_per_process_hosts_several_agents_and_still_equals_the_engine(tmp_path: Path) -> None:
    from zenswarm.analysis.outputs import read_trajectory

    result = _launch(tmp_path, "--per-process", "4")
    assert result.returncode == 0, result.stderr
    assert "9 UAVs in 3 processes" in result.stdout
    pids = json.loads((tmp_path / "pids.json").read_text())
    assert sorted(k for k in pids if k.startswith("uav")) == ["uav-uav9", "uavs-uav1-uav4", "uavs-uav5-uav8"]
    got = read_trajectory(tmp_path / "trajectory.npz")
    assert np.array_equal(got.position, simulate(load_scenario(PAPER4)).position, equal_nan=True)
    assert len(_heard(tmp_path)) == 9  # every agent said how it ended


@pytest.mark.zenoh
@pytest.mark.slow
def test_agents_sharing_their_process_session_equal_the_engine_under_link_conditions(tmp_path: Path) -> None:
    """`--session per-process`: one session for the 4 agents of a process (auth and ACL on: the
    process's user may put on its UAVs' keys), spatial interest, delay, loss and noise; the
    siblings' states reach each other inside the session and still give the engine's flight."""
    from zenswarm.analysis.outputs import read_trajectory

    links = ["--range", "100", "--interest", "spatial", "--cell-size", "50", "--delay", "0.2"]
    links += ["--loss", "0.1", "--noise", "0.5", "--seed", "3"]
    result = _launch(tmp_path, "--per-process", "4", "--session", "per-process", *links)
    assert result.returncode == 0, result.stderr
    assert "9 UAVs in 3 processes" in result.stdout
    comm = CommParams(range=100.0, delay=0.2, loss=0.1, noise=0.5)
    engine = simulate(load_scenario(PAPER4).with_comm(comm, 3))
    got = read_trajectory(tmp_path / "trajectory.npz")
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    heard = _heard(tmp_path)
    assert len(heard) == 9  # every agent ended, and heard its siblings (not itself)
    assert max(heard.values()) < 8 * engine.position.shape[0]


@pytest.mark.zenoh
@pytest.mark.slow
def test_agents_deciding_from_their_process_table_equal_the_engine(tmp_path: Path) -> None:
    """`--session per-process` under a range-limited link: the agents decide lockstep ticks from the
    process's table of states (`zenswarm.agents.table`); a 40 m range with a 0.3 s timeout makes
    peers leave, time out and come back, and the flight is still the engine's, bit for bit."""
    from zenswarm.analysis.outputs import read_trajectory

    links = ["--range", "40", "--timeout", "0.3", "--interest", "spatial", "--cell-size", "20"]
    result = _launch(tmp_path, "--per-process", "4", "--session", "per-process", *links)
    assert result.returncode == 0, result.stderr
    engine = simulate(load_scenario(PAPER4).with_comm(CommParams(range=40.0, timeout=0.3), 0))
    got = read_trajectory(tmp_path / "trajectory.npz")
    assert np.array_equal(got.position, engine.position, equal_nan=True)
    assert len(_heard(tmp_path)) == 9  # every agent arrived


@pytest.mark.zenoh
def test_a_killed_process_of_several_agents_is_named_with_all_its_uavs(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(PAPER4), "--out", str(tmp_path), "--no-plots"]
    proc = subprocess.Popen(
        [*cmd, "--per-process", "3"],
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 90
        while recorded_ticks(tmp_path) < 50:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.1)
        pid = json.loads((tmp_path / "pids.json").read_text())["uavs-uav4-uav6"]
        import os

        os.kill(pid, signal.SIGKILL)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1
    assert re.search(
        rf"error: the process of UAVs uav4, uav5, uav6 \(pid {pid}\) died with signal KILL \(9\) at tick \d+",
        err,
    ), err


# -- the airspace generator ----------------------------------------------------------------------


def test_the_airspace_is_seeded_separated_at_start_and_its_routes_cross() -> None:
    from zenswarm.airspace import AirspaceConfig, airspace_scenario, generate_airspace

    cfg = AirspaceConfig(swarms=8, per_swarm=12)
    assert generate_airspace(3, cfg) == generate_airspace(3, cfg)
    assert generate_airspace(3, cfg) != generate_airspace(4, cfg)
    s = airspace_scenario(3, cfg)
    assert len(s.uavs) == 96 and len({u.swarm for u in s.uavs}) == 8
    assert s.comm.range == 200.0 and s.comm.timeout == 1.0  # peers out of range are forgotten
    pos = np.array([u.position for u in s.uavs])
    swarm = np.array([u.swarm for u in s.uavs])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    other = swarm[:, None] != swarm[None]
    assert d[other].min() >= cfg.min_initial_distance_m
    assert d[~other & (d > 0)].min() >= cfg.d0  # members d0 apart
    assert np.ptp(pos[:, 0]) > 2000.0 and np.ptp(pos[:, 1]) > 2000.0  # several km across
    # straight routes start → target; count the pairs of swarms whose routes cross in the plane
    routes = {u.swarm: (np.array(u.position[:2]), np.array(u.target[:2])) for u in s.uavs}

    def crosses(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
        (p, p2), (q, q2) = a, b
        r, t = p2 - p, q2 - q
        den = r[0] * t[1] - r[1] * t[0]
        if abs(den) < 1e-9:
            return False
        u = ((q - p)[0] * t[1] - (q - p)[1] * t[0]) / den
        v = ((q - p)[0] * r[1] - (q - p)[1] * r[0]) / den
        return 0 <= u <= 1 and 0 <= v <= 1

    labels = sorted(routes)
    pairs = [(a, b) for n, a in enumerate(labels) for b in labels[n + 1 :]]
    assert sum(crosses(routes[a], routes[b]) for a, b in pairs) >= len(pairs) // 2


def test_the_airspace_command_writes_a_scenario_and_names_bad_input(tmp_path: Path) -> None:
    out = tmp_path / "a.toml"
    cmd = [
        sys.executable,
        "-m",
        "zenswarm.cli",
        "airspace",
        "--swarms",
        "3",
        "--per-swarm",
        "5",
        "--seed",
        "2",
    ]
    ok = subprocess.run(
        [*cmd, "--out", str(out)], env=child_env(), capture_output=True, text=True, timeout=60
    )
    assert ok.returncode == 0, ok.stderr
    assert len(load_scenario(out).uavs) == 15
    bad = subprocess.run(
        [*cmd, "--out", str(out), "--range", "-1"],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2
    assert bad.stderr == "zenswarm: error: --range must be a finite number in (0, 1e+06], got -1.0\n"


JOINERS = 450
"""Sessions for the router test: above the 351 an embedded router took with zenoh's shared memory on."""


@pytest.mark.zenoh
def test_one_router_with_auth_takes_hundreds_of_sessions_and_routes_for_the_last(tmp_path: Path) -> None:
    from zenswarm import keys
    from zenswarm.access import Auth, load_credentials
    from zenswarm.airspace import AirspaceConfig, airspace_scenario
    from zenswarm.bus import Bus
    from zenswarm.launch.secrets import write_secrets

    scenario = airspace_scenario(1, AirspaceConfig(swarms=9, per_swarm=JOINERS // 9))
    secrets = write_secrets(tmp_path / "secrets", "many", scenario)
    endpoint = free_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.router", "--listen", endpoint, "--auth", str(secrets.router_config)],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )

    async def join_all() -> tuple[int, list[str]]:
        async with contextlib.AsyncExitStack() as stack:
            buses = []
            for uav in scenario.uavs:  # one session per UAV, each its own user, as a launch has them
                auth = Auth(credentials=load_credentials(secrets.credentials[uav.id]))
                buses.append(await stack.enter_async_context(Bus(endpoint, auth=auth)))
                buses[-1].declare_token(keys.alive("many", "uav", uav.id))
            connected = sum(b.connected() for b in buses)
            return connected, await buses[0].alive(keys.all_alive("many", "uav"), timeout=5.0)

    try:
        wait_accepting(endpoint, router)
        connected, alive = asyncio.run(join_all())
        assert router.poll() is None
    finally:
        router.terminate()
        router.wait(10)
    assert len(scenario.uavs) == JOINERS
    assert connected == JOINERS
    assert set(alive) == {keys.alive("many", "uav", u.id) for u in scenario.uavs}  # each seen by uav1


def test_the_routers_auth_config_goes_in_by_leaf_so_router_json5s_transport_settings_stay() -> None:
    from zenswarm.access import router_overrides
    from zenswarm.router import config_paths

    overrides = router_overrides("r", [("A", "uav1")], Path("/srv/users.txt"))
    paths = config_paths(overrides)
    assert paths["transport/auth/usrpwd/dictionary_file"] == "/srv/users.txt"
    assert isinstance(paths["access_control/rules"], list)
    assert not any(p in paths for p in ("transport", "transport/auth", "access_control"))
    assert config_paths({"a": {"b": {}, "c": [1]}}) == {"a/b": {}, "a/c": [1]}


def test_the_recorders_time_for_the_outputs_grows_with_the_pairs_and_samples() -> None:
    """A 1000-UAV run's metrics are over 500 000 pairs a sample: minutes, not paper-4's seconds."""
    from zenswarm.airspace import airspace_scenario
    from zenswarm.commands.launch import FINISH_TIMEOUT_S, finish_timeout_s

    assert finish_timeout_s(load_scenario(PAPER4)) < FINISH_TIMEOUT_S + 1.0
    assert finish_timeout_s(airspace_scenario(1)) > 20 * FINISH_TIMEOUT_S  # (20 × 50 UAVs, 780 s)
