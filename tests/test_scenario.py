"""Scenario files: the shipped ones load; malformed ones fail naming file, field and problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import SCENARIOS
from zenswarm.params import ParamsError, load_params
from zenswarm.scenario import ScenarioError, load_scenario, parse_scenario

GOOD = """
name = "two"
dt = 0.1
[params]
k = 25.0
[[swarm]]
label = "A"
target = [1000.0, 0.0, 0.0]
[[swarm.uav]]
id = "uav1"
position = [0.0, 0.0, 0.0]
velocity = [5.0, 0.0, 0.0]
[[swarm]]
label = "B"
uav_type = "quadrotor"
target = [-1000.0, 0.0, 0.0]
[[swarm.uav]]
id = "uav2"
position = [400.0, 0.0, 0.0]
velocity = [-4.0, 0.0, 0.0]
"""


def test_every_shipped_scenario_loads():
    files = sorted(SCENARIOS.glob("*.toml"))
    assert len(files) >= 10
    for f in files:
        sc = load_scenario(f)
        assert sc.uavs and sc.name


def test_paper_scenarios_carry_the_tables():
    sc = load_scenario(SCENARIOS / "paper-4.toml")
    assert sc.ids == [f"uav{n}" for n in range(1, 10)]
    assert sc.labels == ["A", "B", "C"]
    uav5 = sc.uavs[4]
    assert uav5.position == (603.0, -17.3, -6.0)  # defect S1: −6, not the printed 6
    printed = load_scenario(SCENARIOS / "paper-4-printed.toml")
    assert printed.uavs[4].position == (603.0, -17.3, 6.0)
    assert sc.params.d0 == 15.0 and sc.params.dt == 0.1 and sc.params.w4 == 548.0


def test_good_scenario_merges_params_and_types():
    sc = parse_scenario(GOOD, source="good.toml")
    assert sc.params.k == 25.0
    assert [u.uav_type for u in sc.uavs] == ["fixed_wing", "quadrotor"]


def test_params_file_overrides_the_scenario(tmp_path: Path):
    f = tmp_path / "p.toml"
    f.write_text("k = 30.0\ncombine = 'exclusive'\n")
    sc = parse_scenario(GOOD, source="good.toml", overrides=load_params(f))
    assert sc.params.k == 30.0 and sc.params.combine == "exclusive"


@pytest.mark.parametrize(
    ("edit", "field", "problem"),
    [
        (lambda s: s.replace('name = "two"', 'name = "two"\ncolour = "red"'), "", "unknown field `colour`"),
        (lambda s: s.replace("[0.0, 0.0, 0.0]", "[0.0, 0.0]", 1), "swarm[0].uav[0].position", "length 3"),
        (lambda s: s.replace('id = "uav2"', 'id = "uav1"'), "swarm[1].uav[0].id", "duplicate UAV id"),
        (lambda s: s.replace('label = "B"', 'label = "A"'), "swarm[1].label", "duplicate swarm label"),
        (
            lambda s: s.replace("[400.0, 0.0, 0.0]", "[nan, 0.0, 0.0]"),
            "swarm[1].uav[0].position[0]",
            "finite",
        ),
        (lambda s: s.replace("[-4.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]"), "swarm[1].uav[0].velocity", "zero"),
        (lambda s: s.replace('"quadrotor"', '"blimp"'), "swarm[1].uav_type", "Invalid enum value 'blimp'"),
        (lambda s: s.replace('name = "two"\n', ""), "", "missing required field `name`"),
        (lambda s: s.replace("k = 25.0", "k = -1.0"), "", "`k`"),
        (lambda s: s.replace("k = 25.0", "d0 = 12.0"), "params.d0", "the top-level `d0`"),
        (lambda s: s.replace("dt = 0.1", "dt = 0.0"), "dt", "> 0"),
        (lambda s: s.replace("[5.0, 0.0, 0.0]", "[3.0, 0.0, 0.0]"), "swarm[0].uav[0].velocity", "v0"),
        (lambda s: s.replace("[-4.0, 0.0, 0.0]", "[-2.0, 0.0, 4.0]"), "swarm[1].uav[0].velocity", "pitch"),
    ],
)
def test_malformed_scenario_names_file_field_and_problem(edit, field, problem):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(edit(GOOD), source="bad.toml")
    msg = str(err.value)
    assert msg.startswith("bad.toml: ")
    assert problem in msg
    if field:
        assert f"`{field}`" in msg


def test_missing_file_and_broken_toml_are_clear(tmp_path: Path):
    with pytest.raises(ScenarioError, match=r"nope\.toml: no such file"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match=r"broken\.toml: not valid TOML"):
        load_scenario(bad)


def test_bad_params_file_names_file_and_key(tmp_path: Path):
    f = tmp_path / "p.toml"
    f.write_text("kk = 3.0\n")
    with pytest.raises(ParamsError, match=r"p.toml: .*unknown field `kk`"):
        load_params(f)


def test_a_folder_given_as_a_scenario_or_params_file_is_a_one_line_error(tmp_path, capsys):
    from zenswarm.cli import main

    scenario = str(Path(__file__).resolve().parents[1] / "scenarios" / "t1.toml")
    assert main(["simulate", str(tmp_path), "--no-plots", "--out", str(tmp_path / "a")]) == 2
    assert (
        main(["simulate", scenario, "--params", str(tmp_path), "--no-plots", "--out", str(tmp_path / "b")])
        == 2
    )
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f"zenswarm: error: {tmp_path}: is a folder, not a file"] * 2
