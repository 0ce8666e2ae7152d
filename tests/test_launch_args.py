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
