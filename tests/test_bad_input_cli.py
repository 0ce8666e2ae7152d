"""Bad input through the command line: one line on stderr, exit 2, no traceback, no hang."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from zenswarm.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "t1.toml"


def _one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith("zenswarm: error: ") and err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.mark.parametrize("command", ["simulate", "launch"])
def test_fifo_folder_huge_and_device_inputs(command, tmp_path, capsys):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    huge = tmp_path / "huge.toml"
    with huge.open("wb") as fh:
        fh.truncate(17 * 1024 * 1024)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"name = \xff\xfe\x00")
    for path, needle in [
        (fifo, "not a regular file"),
        (tmp_path, "is a folder"),
        (huge, "too large"),
        (Path("/dev/zero"), "not a regular file"),
        (binary, "not a text file"),
        (tmp_path / "missing.toml", "no such file"),
    ]:
        assert main([command, str(path), "--out", str(tmp_path / "out")]) == 2
        _one_line_error(capsys, needle)
        assert main([command, str(SCENARIO), "--params", str(path), "--out", str(tmp_path / "o")]) == 2
        _one_line_error(capsys, needle)


@pytest.mark.parametrize("command", ["simulate", "launch"])
@pytest.mark.parametrize("name", ["../escape", "a/b", "/abs", ".hidden", "x" * 65, "nul\\u0000"])
def test_unsafe_names_are_refused(command, name, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = SCENARIO.read_text()
    bad = tmp_path / "bad.toml"
    for old, new in [("name = ", f'name = "{name}"\n_old = '), ('id = "', f'id = "{name}"\n_x = "')]:
        bad.write_text(text.replace(old, new, 1).replace("\n_old = ", "\n#").replace('\n_x = "', '\n#"'))
        assert main([command, str(bad)]) == 2
        _one_line_error(capsys, "matching regex", "field `")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize("command", ["simulate", "launch"])
def test_unwritable_out(command, tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("")
    assert main([command, str(SCENARIO), "--out", str(a_file)]) == 2
    _one_line_error(capsys, "not a folder")
    assert main([command, str(SCENARIO), "--out", str(a_file / "sub")]) == 2
    _one_line_error(capsys, "is a file")
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        assert main([command, str(SCENARIO), "--out", str(ro)]) == 2
        _one_line_error(capsys, "cannot write")


@pytest.mark.parametrize(
    "flags",
    [
        ["--listen", "udp/127.0.0.1:7447"],
        ["--listen", "127.0.0.1:7447"],
        ["--connect", "tcp/127.0.0.1:99999"],
        ["--connect", "tcp/host name:7447"],
        ["--listen", "tcp/" + "h" * 10_000 + ":1"],
        ["--mode", "realtime", "--rate", "nan"],
        ["--mode", "realtime", "--rate", "1e308"],
        ["--seed", "-1"],
        ["--delay", "inf"],
        ["--run-id", "a/b"],
        ["--run-id", "x" * 10_000],
    ],
)
def test_launch_flags_out_of_range(flags, tmp_path, capsys):
    assert main(["launch", str(SCENARIO), "--out", str(tmp_path / "out"), *flags]) == 2
    _one_line_error(capsys)


@pytest.mark.parametrize(
    "flags", [["--jitter", "1e308"], ["--jitter", "nan"], ["--jitter", "-1"], ["--seed", "-1"]]
)
def test_simulate_flags_out_of_range(flags, tmp_path, capsys):
    assert main(["simulate", str(SCENARIO), "--out", str(tmp_path / "out"), *flags]) == 2
    _one_line_error(capsys)
