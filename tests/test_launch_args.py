"""`zenswarm launch` argument checks: each bad combination is one line on stderr and exit code 2,
before anything is started."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from tests.helpers import SCENARIOS
from zenswarm.cli import main
from zenswarm.commands import launch


@pytest.fixture
def launched(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Stands in for the distributed run (no router, no processes): records each mode launched."""
    modes: list[str] = []

    async def fake_launch(args: argparse.Namespace, *_: object) -> int:
        modes.append(args.mode)
        return 0

    monkeypatch.setattr(launch, "_launch", fake_launch)
    return modes


@pytest.mark.parametrize("mode", [[], ["--mode", "lockstep"]])
def test_rate_in_lockstep_mode_is_an_error(
    mode: list[str], launched: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # --rate used to be ignored silently in lockstep mode (the clock paces nothing there)
    argv = ["launch", str(SCENARIOS / "t1.toml"), "--out", str(tmp_path), "--rate", "10", *mode]
    assert main(argv) == 2
    said = "zenswarm: error: --rate applies to --mode realtime only"
    assert capsys.readouterr().err == f"{said} (a lockstep clock ticks as fast as the UAVs go)\n"
    assert launched == []


def test_rate_is_taken_in_realtime_mode_and_optional_in_both(launched: list[str], tmp_path: Path) -> None:
    t1 = str(SCENARIOS / "t1.toml")
    assert main(["launch", t1, "--out", str(tmp_path / "a"), "--mode", "realtime", "--rate", "10"]) == 0
    assert main(["launch", t1, "--out", str(tmp_path / "b"), "--mode", "realtime"]) == 0
    assert main(["launch", t1, "--out", str(tmp_path / "c")]) == 0
    assert launched == ["realtime", "realtime", "lockstep"]


def test_strict_applies_to_realtime_only(
    launched: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t1 = str(SCENARIOS / "t1.toml")
    assert main(["launch", t1, "--out", str(tmp_path), "--strict"]) == 2
    assert capsys.readouterr().err == "zenswarm: error: --strict applies to --mode realtime only\n"
    assert main(["launch", t1, "--out", str(tmp_path), "--mode", "realtime", "--strict"]) == 0
    assert launched == ["realtime"]


@pytest.mark.parametrize(
    ("flag", "env", "n_uavs", "want"),
    [
        (None, None, 9, None),  # zenoh's own 10 s
        (None, None, launch.LARGE_RUN_UAVS + 1, f"{launch.LARGE_RUN_LEASE_S:g}"),
        (30.0, None, 9, "30"),
        (None, "45", launch.LARGE_RUN_UAVS + 1, "45"),  # the user's environment wins over the default
        (20.0, "45", 9, "20"),  # and the flag over the environment
    ],
)
def test_the_lease_of_a_launch(
    flag: float | None, env: str | None, n_uavs: int, want: str | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zenswarm import broker_config

    monkeypatch.setenv(broker_config.LEASE_ENV, env or "")  # (restored after the test, set or not)
    if env is None:
        monkeypatch.delenv(broker_config.LEASE_ENV)
    assert launch._apply_lease(flag, n_uavs) is None
    assert launch.os.environ.get(broker_config.LEASE_ENV) == want


@pytest.mark.parametrize(
    ("argv", "env", "said"),
    [
        (["--lease", "0.5"], None, "--lease must be a finite number in [1, 3600], got 0.5"),
        (["--lease", "nan"], None, "--lease must be a finite number in [1, 3600], got nan"),
        ([], "ten", "ZENSWARM_LEASE='ten': must be a number of seconds in [1, 3600]"),
    ],
)
def test_a_bad_lease_is_one_line(
    argv: list[str],
    env: str | None,
    said: str,
    launched: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from zenswarm import broker_config

    monkeypatch.setenv(broker_config.LEASE_ENV, env or "")  # (restored after the test, set or not)
    if env is None:
        monkeypatch.delenv(broker_config.LEASE_ENV)
    assert main(["launch", str(SCENARIOS / "t1.toml"), "--out", str(tmp_path), "--insecure", *argv]) == 2
    assert capsys.readouterr().err == f"zenswarm: error: {said}\n"
    assert launched == []


def test_the_lease_reaches_the_zenoh_config_of_router_and_clients(monkeypatch: pytest.MonkeyPatch) -> None:
    from zenswarm import broker_config
    from zenswarm.bus import BusError, _config

    monkeypatch.setenv(broker_config.LEASE_ENV, "60")
    for name in broker_config.NAMES:
        assert _config(name).get_json("transport/link/tx/lease") == "60000"
    monkeypatch.delenv(broker_config.LEASE_ENV)
    assert _config("client.json5").get_json("transport/link/tx/lease") == "10000"  # zenoh's default
    monkeypatch.setenv(broker_config.LEASE_ENV, "-3")
    with pytest.raises(BusError, match="ZENSWARM_LEASE='-3'"):
        _config("client.json5")
