"""The command line's habits: `--version`, every default in `--help`, a `--help` that imports no
numpy (it starts fast: benchmarks/README.md), each command's one-line help without importing it."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

import zenswarm
from tests.conftest import child_env, free_endpoint
from tests.helpers import SCENARIOS
from zenswarm.cli import COMMANDS, HELPS, HelpFormatter, build_parser, main


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == f"zenswarm {zenswarm.__version__}\n"


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_default_is_in_the_help(name: str) -> None:
    cmd = _subparsers(build_parser())[name]
    assert cmd.formatter_class is HelpFormatter
    text = " ".join(cmd.format_help().split())
    for action in cmd._actions:
        default = action.default
        if default is None or default is False or default == argparse.SUPPRESS or not action.help:
            continue
        helped = " ".join(action.help.split())
        assert helped in text
        after = text.split(helped, 1)[1].lstrip()
        assert "default" in helped.lower() or after.startswith(f"(default: {default})"), action.dest


def test_a_default_is_shown_once() -> None:
    text = " ".join(_subparsers(build_parser())["optimize"].format_help().split())
    assert "generation budget (default: 100)" in text
    assert "--workers W processes (default: " in text


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_the_cheap_help_is_the_commands_own(name: str) -> None:
    assert HELPS.get(name) == importlib.import_module(COMMANDS[name]).HELP


def test_help_imports_no_command_and_no_numpy() -> None:
    code = (
        "import sys\nfrom zenswarm.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'msgspec', 'zenoh', 'tqdm')"
        " or m.startswith('zenswarm.commands.')), file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=child_env())
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip() == "[]"
    for name, text in HELPS.items():
        assert name in out.stdout and text[:40] in " ".join(out.stdout.split())


def test_a_command_imports_only_its_own_module() -> None:
    code = (
        "import sys\nfrom zenswarm.cli import main\n"
        "try:\n    main(['report', '--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in sys.modules if m.startswith('zenswarm.commands.')), file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=child_env())
    assert out.stderr.strip() == "['zenswarm.commands.report']"
    assert "--no-plots" in out.stdout


def test_an_unknown_command_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["simulat"])
    assert stop.value.code == 2
    assert "invalid choice: 'simulat'" in capsys.readouterr().err


@pytest.mark.zenoh
def test_a_connect_to_a_dead_port_is_one_line_naming_the_endpoint_exit_2(tmp_path: Path) -> None:
    endpoint = free_endpoint()  # nothing listens there
    argv = ["launch", str(SCENARIOS / "t1.toml"), "--connect", endpoint, "--insecure"]
    out = subprocess.run(
        [sys.executable, "-m", "zenswarm.cli", *argv, "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        env=child_env(),
        timeout=60,
    )
    assert out.returncode == 2
    lines = out.stderr.splitlines()
    said = f"zenswarm: error: cannot connect to the zenoh router at {endpoint}: nothing accepts connections"
    assert lines[-1] == f"{said} there"
    assert [line for line in lines if "error" in line.lower()] == lines[-1:]
    assert ".rs" not in out.stderr and "Traceback" not in out.stderr


def test_params_lists_every_key_with_unit_default_bounds_and_meaning(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from zenswarm.avoidance import BUILTIN, resolve
    from zenswarm.comm import CommParams
    from zenswarm.params import Params

    assert main(["params", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    by_table: dict[str, set[str]] = {}
    for row in rows:
        assert row["unit"] not in ("", "?") and len(row["meaning"]) > 8 and row["valid"], row
        by_table.setdefault(row["table"], set()).add(row["key"])
    assert by_table["model"] == {f.name for f in msgspec.structs.fields(Params)}
    assert by_table["comm"] == {f.name for f in msgspec.structs.fields(CommParams)}
    for name in BUILTIN:
        assert by_table[f"avoidance {name}"] == {
            f.name for f in msgspec.structs.fields(resolve(name).params)
        } - {"rule"}
    assert len(rows) >= 60
    d0 = next(r for r in rows if r["key"] == "d0")
    assert (d0["unit"], d0["default"], d0["valid"]) == ("m", "15", "number in (0, 1e+06]")
    mode = next(r for r in rows if r["key"] == "alignment_mode")
    assert mode["valid"] == "friction | plain"
    w1 = next(r for r in rows if r["key"] == "w1")
    assert w1["search"] == "0.001..1000 (log)"


def test_params_of_some_keys_and_an_unknown_one(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["params", "d0", "m_on"]) == 0
    out = capsys.readouterr().out
    assert "  d0 " in out and "  m_on " in out and "  w1 " not in out
    assert main(["params", "d_0"]) == 2
    assert capsys.readouterr().err == (
        "zenswarm: error: no parameter key `d_0`; did you mean `d0`? (zenswarm params lists them)\n"
    )


@pytest.mark.parametrize(
    ("where", "old", "new", "said"),
    [
        ("scenario", "name = ", "nme = ", "Object contains unknown field `nme`; did you mean `name`?"),
        (
            "scenario",
            'label = "',
            'lable = "',
            "field `swarm[0]`: Object contains unknown field `lable`; did you mean `label`?",
        ),
        (
            "scenario",
            'uav_type = "fixed_wing"',
            'uav_type = "fixedwing"',
            "`swarm[0].uav_type`: Invalid enum value 'fixedwing'; expected one of 'fixed_wing', 'quadrotor'",
        ),
        ("params", "", "D_safe = 100.0\n", "Object contains unknown field `D_safe`; did you mean `D_safe2`?"),
        ("params", "", 'combine = "both"\n', "expected one of 'additive', 'exclusive'"),
        (
            "params",
            "",
            '[avoidance]\nrule = "vo"\nb_onn = 1.0\n',
            "unknown field `b_onn`; did you mean `b_on`?",
        ),
        (
            "params",
            "",
            'avoidance = "voo"\n',
            'use "paper", "vo" or "package.module:name"; did you mean "vo"?',
        ),
    ],
)
def test_unknown_keys_get_a_did_you_mean_and_enums_their_values(
    where: str, old: str, new: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = tmp_path / "s.toml"
    text = (SCENARIOS / "t1.toml").read_text()
    scene.write_text(text.replace(old, new, 1) if where == "scenario" else text)
    params = tmp_path / "p.toml"
    params.write_text(new)
    argv = ["simulate", str(scene), "--out", str(tmp_path / "o")]
    assert main(argv + (["--params", str(params)] if where == "params" else [])) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(
        f"zenswarm: error: {scene if where == 'scenario' else params}: "
    )
    assert said in err, err


def test_the_safe_distance_is_d0_and_the_former_name_reads_with_a_note(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (SCENARIOS / "t1.toml").read_text()
    assert "\nd0 = 15.0\n" in text
    old = tmp_path / "old.toml"
    old.write_text(text.replace("\nd0 = 15.0\n", "\nsafe_distance = 12.0\n"))
    assert main(["simulate", str(old), "--out", str(tmp_path / "a"), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert f"zenswarm: note: {old}: `safe_distance` is the former name of `d0`; write `d0 = 12.0`\n" in err
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["safe_distance_m"] == 12.0
    both = tmp_path / "both.toml"
    both.write_text(text.replace("\nd0 = 15.0\n", "\nd0 = 15.0\nsafe_distance = 12.0\n"))
    assert main(["simulate", str(both), "--out", str(tmp_path / "b")]) == 2
    said = "`safe_distance` is the former name of `d0`: give `d0` only"
    assert capsys.readouterr().err == f"zenswarm: error: {both}: field `safe_distance`: {said}\n"


def test_a_sweep_file_gets_a_did_you_mean_and_its_enum_values(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (SCENARIOS / "sweeps" / "example.toml").read_text()
    for old, new, said in [
        ("\nseeds = ", "\nseed = ", "unknown field (known: "),
        ("\nseeds = ", "\nseed = ", "; did you mean `seeds`?\n"),
        (
            'runtime = "engine"',
            'runtime = "engin"',
            "Invalid enum value 'engin'; expected one of 'engine', 'launch'\n",
        ),
    ]:
        sweep = tmp_path / "sweeps" / "s.toml"  # (beside the paper scenarios it names: ../paper-?.toml)
        sweep.parent.mkdir(exist_ok=True)
        sweep.write_text(text.replace(old, new, 1))
        assert main(["sweep", str(sweep), "--out", str(tmp_path / "o"), "--dry-run"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and said in err, err
