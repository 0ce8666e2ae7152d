"""Avoidance rules as plug-ins: one interface, chosen in the parameters, bit-equal in every runtime.

`zenswarm.conformance.check_rule` flies a rule in the engine, the batched engine, the agents'
logic in memory and a real lockstep launch; every shipped rule and the worked example
(`examples/keep_right.py`) pass it, and a rule that is not written for it is caught.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from zenswarm.avoidance import Avoidance, AvoidanceParams, Encounter, RuleError, no_threats, resolve
from zenswarm.conformance import ConformanceError, check_rule
from zenswarm.optimize.checkpoint import load_checkpoint
from zenswarm.optimize.config import RunConfig
from zenswarm.optimize.runner import run as run_cma
from zenswarm.optimize.space import Space
from zenswarm.params import Params, ParamsError, load_params, params_table, params_toml

RULES = ["paper", "vo", "examples.keep_right:RULE"]
EXAMPLE = "examples.keep_right:RULE"


@pytest.mark.parametrize("rule", RULES)
def test_every_rule_is_bit_equal_in_the_engine_the_batched_engine_and_the_agents(rule: str) -> None:
    scenarios = [ROOT / "scenarios" / "t6.toml", ROOT / "scenarios" / "paper-1.toml"]
    results = check_rule(rule, scenarios, runtimes=("engine", "batched", "agents"))
    assert [c.runtime for c in results] == ["engine", "batched", "agents"] * 2
    assert all(c.bit_equal and c.max_abs_diff_m == 0.0 for c in results)


@pytest.mark.zenoh
@pytest.mark.slow
@pytest.mark.parametrize("rule", RULES)
def test_every_rule_is_bit_equal_in_a_lockstep_launch(rule: str, tmp_path: Path) -> None:
    results = check_rule(rule, [ROOT / "scenarios" / "paper-4.toml"], runtimes=("launch",), workdir=tmp_path)
    assert [c.runtime for c in results] == ["engine", "launch"]
    assert results[1].bit_equal and results[1].steps > 1000
    recorded = json.loads((tmp_path / "paper-4-three-swarms" / "launch" / "metrics.json").read_text())
    assert recorded["n_uavs"] == 9


class _DependsOnTheBatch:
    """Not conformant: it turns by an angle that depends on how many UAVs decide at once (the
    engine decides for all, a UAV process for itself only)."""

    name = "batch_dependent"
    params = AvoidanceParams
    row_gains: tuple[str, ...] = ()
    conflict_keeps = "target"
    bounds: dict[str, object] = {}  # noqa: RUF012
    hysteresis: tuple[tuple[str, str], ...] = ()

    def gains(self, q: AvoidanceParams, p: Params) -> dict[str, float]:
        return {}

    def decide(self, enc: Encounter, q: AvoidanceParams, p: Params) -> Avoidance:
        latched, threats = no_threats(enc)
        tilt = 0.001 * len(enc.focal)
        direction = enc.goal_dir + tilt * np.array([[0.0], [0.0], [1.0]])
        return Avoidance(
            latched=latched, threats=threats, direction=direction / np.linalg.norm(direction, axis=0)
        )


BATCH_DEPENDENT = _DependsOnTheBatch()


def test_a_rule_that_depends_on_the_batch_is_caught() -> None:
    with pytest.raises(ConformanceError, match=r"agents .* DIFFERS"):
        check_rule(f"{__name__}:BATCH_DEPENDENT", [ROOT / "scenarios" / "t1.toml"], runtimes=("agents",))


def test_a_rule_is_chosen_by_name_or_table_and_its_parameters_are_its_own() -> None:
    p = Params(avoidance="paper")
    assert p.rule is resolve("paper")
    assert p.avoidance.m_on == 0.5
    q = p.with_overrides({"avoidance": {"m_on": 1.0}})  # same rule: updates its parameters
    assert (q.avoidance.rule, q.avoidance.m_on, q.avoidance.m_off) == ("paper", 1.0, 3.0)
    r = q.with_overrides({"avoidance": "vo"})  # another rule: its defaults
    assert r.avoidance.rule == "vo" and r.avoidance.b_on == 5.0
    assert not hasattr(Params(), "m_on") and not hasattr(Params(), "vo_b_on")  # not flat any more
    example = Params(avoidance={"rule": EXAMPLE, "turn": 0.3})
    assert example.rule.name == "keep_right" and example.avoidance.turn == 0.3
    # a table round-trips, and so does the JSON the recordings keep
    assert Params().with_overrides(params_table(example)) == example
    import msgspec

    assert msgspec.json.decode(msgspec.json.encode(example), type=Params) == example


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"avoidance": "orca"}, 'unknown avoidance rule "orca": use "paper", "vo" or "package.module:name"'),
        ({"avoidance": "no_such_module:RULE"}, "cannot import no_such_module"),
        ({"avoidance": "examples.keep_right:NOPE"}, "examples.keep_right has no attribute NOPE"),
        ({"avoidance": "math:pi"}, "does not provide name, params, row_gains"),
        ({"avoidance": {"rule": "paper", "m_on": "wide"}}, "avoidance.m_on: Expected `float`, got `str`"),
        ({"avoidance": {"rule": "vo", "m_on": 1.0}}, "unknown field `m_on`"),
        ({"avoidance": {"rule": "paper", "m_on": 9.0}}, "m_off (3.0) must be >= m_on (9.0)"),
        ({"avoidance": ["paper", "vo"]}, "avoidance"),  # a grid's list in a [params] table
        (
            {"m_on": 1.0},
            "`m_on` is a parameter of the avoidance rule 'paper': set it in the `avoidance` table",
        ),
    ],
)
def test_bad_rule_choices_are_one_line_errors_naming_the_key(table: dict[str, object], message: str) -> None:
    with pytest.raises((ParamsError, RuleError)) as err:
        Params().with_overrides(table, source="f.toml")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_a_plug_in_beside_the_scenario_runs_from_the_command_line(tmp_path: Path) -> None:
    shutil.copy(ROOT / "examples" / "keep_right.py", tmp_path / "my_rule.py")
    scenario = (ROOT / "scenarios" / "paper-1.toml").read_text()
    scenario = scenario.replace('avoidance = "paper"', 'avoidance = { rule = "my_rule:RULE", turn = 0.5 }')
    assert "my_rule:RULE" in scenario
    (tmp_path / "mine.toml").write_text(scenario)
    zenswarm = Path(sys.executable).with_name("zenswarm")
    done = subprocess.run(
        [str(zenswarm), "simulate", "mine.toml", "--out", "run", "--no-plots"],
        cwd=tmp_path,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["violations"] == 0 and metrics["all_arrived"]


def test_a_plug_in_rules_declared_parameters_are_optimised(tmp_path: Path) -> None:
    base = {"avoidance": {"rule": EXAMPLE}}
    names = ("w1", "margin", "turn")
    space = Space(names, Params().with_overrides(base))
    assert space.params([0.5, 1.0, 0.0]).avoidance.margin == 20.0  # its bounds
    assert space.params([0.5, 1.0, 0.0]).avoidance.margin_off == 20.0  # its hysteresis, raised
    cfg = RunConfig(names=names, base=base, x0=(0.5,) * 3, popsize=2, scenes=2, seed=5, max_scene_s=10.0)
    run_cma(cfg, tmp_path, generations=1, workers=2, progress=False, log=lambda _m: None)  # spawned workers
    _, state = load_checkpoint(tmp_path)
    best = Params().with_overrides(load_params(tmp_path / "best.toml").table)
    assert best == cfg.space().params(state.best_x)
    assert best.avoidance.rule == EXAMPLE


def test_a_params_file_reproduces_every_parameter(tmp_path: Path) -> None:
    p = Params(avoidance={"rule": "paper", "k_cpa": 7.5, "m_on": 1.25}, w1=300.1 / 3.0)
    f = tmp_path / "p.toml"
    f.write_text(params_toml(p, ["a comment"]))
    assert f.read_text().startswith("# a comment\n")
    assert Params().with_overrides(load_params(f).table) == p
