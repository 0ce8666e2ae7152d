"""Runs are traceable and never overwritten: an output folder holding an earlier run is refused
unless --force (a default folder gets a fresh -N suffix), every run writes manifest.json, and the
progress is real in a log too (true totals, a "writing outputs" phase, plain lines off a terminal)."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import child_env
from tests.helpers import SCENARIOS, with_t_max
from zenswarm.cli import main
from zenswarm.progress import Progress


def _manifest(out: Path) -> dict[str, object]:
    doc: dict[str, object] = json.loads((out / "manifest.json").read_text())
    return doc


def test_an_earlier_run_is_refused_and_replaced_only_with_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = with_t_max(SCENARIOS / "t1.toml", 5.0, tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", str(scene), "--out", str(out), "--no-plots"]) == 0
    first = (out / "metrics.json").read_bytes()
    (out / "states.log").write_bytes(b"a launch's recording")  # as if a launch had run here before
    capsys.readouterr()
    assert main(["simulate", str(scene), "--out", str(out), "--no-plots", "--jitter", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"zenswarm: error: --out {out}: holds an earlier run ("), (
        err
    )
    assert "--force" in err
    assert (out / "metrics.json").read_bytes() == first and (out / "states.log").exists()
    keep = out / "notes.txt"
    keep.write_text("mine")
    assert main(["simulate", str(scene), "--out", str(out), "--no-plots", "--jitter", "1", "--force"]) == 0
    assert (out / "metrics.json").read_bytes() != first
    assert not (out / "states.log").exists()  # nothing of the earlier run is left to mix in
    assert keep.read_text() == "mine"  # and nothing it does not know is removed
    assert _manifest(out)["command_line"][-1] == "--force"  # type: ignore[index]


def test_a_launch_refuses_a_folder_with_an_earlier_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "states.log").write_bytes(b"ZSWLOG2\n")
    assert main(["launch", str(SCENARIOS / "t1.toml"), "--out", str(out), "--insecure"]) == 2
    assert "holds an earlier run (states.log)" in capsys.readouterr().err
    assert (out / "states.log").read_bytes() == b"ZSWLOG2\n"


def test_the_default_folder_gets_a_fresh_suffix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    scene = with_t_max(SCENARIOS / "t1.toml", 2.0, tmp_path)
    for _ in range(3):
        assert main(["simulate", str(scene), "--no-plots"]) == 0
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["t1", "t1-2", "t1-3"]
    assert "zenswarm: note: runs/t1 holds an earlier run; writing to runs/t1-3" in capsys.readouterr().err
    assert all((tmp_path / "runs" / n / "manifest.json").is_file() for n in ("t1", "t1-2", "t1-3"))


def test_simulate_writes_a_manifest(tmp_path: Path) -> None:
    scene = with_t_max(SCENARIOS / "t1.toml", 3.0, tmp_path)
    out = tmp_path / "run"
    argv = ["simulate", str(scene), "--out", str(out), "--no-plots", "--seed", "7", "--loss", "0.1"]
    assert main(argv) == 0
    m = _manifest(out)
    assert m["command"] == "simulate" and m["command_line"] == ["zenswarm", *argv]
    assert m["outcome"] == "ok" and isinstance(m["wall_s"], float) and m["wall_s"] > 0
    assert m["seeds"] == {"seed": 7, "comm_seed": 7}
    params = m["parameters"]
    assert isinstance(params, dict)
    assert params["params"]["t_max"] == 3.0 and params["params"]["avoidance"]["rule"] == "paper"
    assert params["comm"]["loss"] == 0.1
    assert list(m["inputs"]) == [str(scene)]  # type: ignore[call-overload]
    assert m["zenswarm"] == __import__("zenswarm").__version__
    assert set(m["packages"]) >= {"numpy", "msgspec", "eclipse-zenoh"}  # type: ignore[arg-type]
    assert "pytest" not in m["packages"]  # type: ignore[operator]
    assert m["python"] == ".".join(map(str, sys.version_info[:3]))
    assert m["host"]["cpus"] >= 1  # type: ignore[index]
    assert m["git_revision"] is None or len(str(m["git_revision"]).removesuffix("-dirty")) == 40


@pytest.mark.zenoh
def test_the_manifest_reads_package_versions_as_importlib_metadata_does() -> None:
    from importlib import metadata

    from zenswarm.manifest import _name, package_versions

    wanted = {
        _name(r.split(";")[0]) for r in metadata.requires("zenswarm") or [] if 'extra == "dev"' not in r
    }
    expected = {}
    for name in wanted:
        try:
            expected[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    assert package_versions() == expected
    assert "numpy" in expected


def test_a_launch_writes_a_manifest_when_it_starts_and_when_it_ends(tmp_path: Path) -> None:
    scene = with_t_max(SCENARIOS / "t1.toml", 3.0, tmp_path)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", str(scene), "--out", str(out), "--no-plots"]
    done = subprocess.run(cmd, capture_output=True, text=True, env=child_env(), timeout=120)
    assert done.returncode == 0, done.stderr
    m = _manifest(out)
    assert m["command"] == "launch" and m["outcome"] == "ok" and m["runtime"] == "zenoh-lockstep"
    assert str(m["run_id"]).startswith("t1-") and m["seeds"] == {"seed": 0, "comm_seed": 0}
    # not a terminal: plain progress lines, the true total, then the outputs phase
    lines = [line for line in done.stderr.splitlines() if line.startswith("launch: ")]
    assert lines[-2].startswith("launch: 30/30 ticks (100 %), ") and lines[-2].endswith(
        ", writing outputs (recorder)"
    )
    assert lines[-1].startswith("launch: 30/30 ticks (100 %), ") and lines[-1].endswith(", done")


def test_optimize_refuses_an_earlier_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "opt"
    out.mkdir()
    (out / "params.toml").write_text("k = 1.0\n")
    assert main(["optimize", "--out", str(out), "--generations", "1"]) == 2
    assert "holds an earlier run (params.toml)" in capsys.readouterr().err
    assert main(["optimize", "--out", str(out), "--resume", "--force"]) == 2
    assert (out / "params.toml").read_text() == "k = 1.0\n" and not (out / "manifest.json").exists()


def test_simulate_progress_off_a_terminal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = SCENARIOS / "paper-1.toml"  # its swarms arrive at 154.6 s, long before t_max = 250 s
    assert main(["simulate", str(scene), "--out", str(tmp_path / "run"), "--no-plots"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("simulate: ")]
    assert lines[0].startswith("simulate: 250/2500 steps (10 %), ")
    assert lines[-2].startswith("simulate: 1546/1546 steps (100 %), ")
    assert lines[-2].endswith(", writing outputs")
    assert lines[-1].startswith("simulate: 1546/1546 steps (100 %), ") and lines[-1].endswith(", done")


def test_progress_lines_every_ten_percent_or_ten_seconds() -> None:
    stream = io.StringIO()
    with Progress(200, label="x", unit="steps", stream=stream, every_s=3600.0) as bar:
        for _ in range(200):
            bar.update()
            if bar.done == 50:
                bar.describe("half-way")
    lines = stream.getvalue().splitlines()
    assert [line.split(",")[0] for line in lines] == [
        f"x: {n}/200 steps ({n // 2} %)" for n in range(20, 201, 20)
    ] + ["x: 200/200 steps (100 %)"]
    assert lines[-1].endswith(", done") and ", half-way" in lines[3]
    quiet = io.StringIO()
    with Progress(10, label="x", unit="steps", stream=quiet, enabled=False) as bar:
        bar.update(10)
    assert quiet.getvalue() == ""


def test_battery_refuses_an_earlier_battery_and_force_leaves_no_stale_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bat"
    args = ["battery", "--seed", "5", "--out", str(out), "--swarms", "2", "--uavs", "3"]
    assert main([*args, "--count", "3"]) == 0
    assert main([*args, "--count", "2"]) == 2
    assert "holds an earlier run (manifest.json, enc-s5-0000.toml" in capsys.readouterr().err
    assert main([*args, "--count", "2", "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["enc-s5-0000.toml", "enc-s5-0001.toml", "manifest.json"]
    m = _manifest(out)
    assert m["command"] == "battery" and m["seeds"] == {"seed": 5} and m["outcome"] == "ok"


@pytest.mark.zenoh
def test_a_failed_launch_over_an_earlier_run_keeps_none_of_it_and_its_manifest_names_the_failure(
    tmp_path: Path,
) -> None:
    from tests.test_distributed import launching, pids_of, recorded_ticks, wait_for

    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text('{"scenario": "an earlier run"}')
    with launching("t1", out, "--force") as proc:
        wait_for(lambda: recorded_ticks(out) >= 20, 60, "20 recorded ticks")
        m = _manifest(out)
        assert m["outcome"] == "running" and m["wall_s"] is None  # written when it starts
        pid = pids_of(out)["uav-a1"]
        os.kill(pid, signal.SIGKILL)
        _stdout, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    m = _manifest(out)
    assert m["outcome"] == "failed" and f"UAV a1 (pid {pid}) died with signal KILL" in str(m["error"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "t1" and metrics["steps"] >= 20  # rebuilt from this run's recording
