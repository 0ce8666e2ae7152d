"""Conformance of an avoidance rule: one flight in every runtime, compared bit for bit.

`check_rule(rule, scenarios)` flies each scenario with `rule` (a name, ``"package.module:name"`` or
a full `avoidance` table) in

* ``engine``: the in-process engine (`zenswarm.engine.simulate`), the reference;
* ``batched``: the batched engine of `optimize`, the scenario stacked beside a shifted copy of
  itself flying other weights (`zenswarm.optimize.batch.run_blocks`);
* ``agents``: every UAV's `UavLogic` in one process, messages delivered in memory;
* ``launch``: a real lockstep launch, one OS process per UAV behind a Zenoh router
  (`zenswarm launch`, in a subprocess),

and compares every position [m] with the engine's. A rule whose pair terms are elementwise and
whose per-focal reductions run in pair order (`zenswarm.vectors`) passes; anything else shows up
here as a mismatch. `zenswarm check-rule` is the command-line face of it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from zenswarm.agents.memory import fly_in_memory
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.engine import simulate
from zenswarm.optimize.batch import run_blocks
from zenswarm.params import ParamOverrides, params_toml
from zenswarm.scenario import Scenario, load_scenario
from zenswarm.vectors import F64

RUNTIMES: tuple[str, ...] = ("engine", "batched", "agents", "launch")
LAUNCH_TIMEOUT_S = 300.0


class ConformanceError(AssertionError):
    """A runtime flew the rule differently from the engine; the message lists every mismatch."""


@dataclass(frozen=True, slots=True)
class Comparison:
    """One scenario in one runtime against the engine: steps flown and the largest difference [m]."""

    scenario: str
    runtime: str
    steps: int
    max_abs_diff_m: float
    bit_equal: bool
    detail: str = ""

    def line(self) -> str:
        verdict = "bit-equal" if self.bit_equal else f"DIFFERS ({self.detail})"
        return f"{self.scenario:<24} {self.runtime:<8} {self.steps:>6} steps  {verdict}"


def check_rule(
    rule: str | Mapping[str, Any],
    scenarios: Sequence[str | Path],
    *,
    runtimes: Sequence[str] = RUNTIMES,
    workdir: Path | None = None,
) -> list[Comparison]:
    """Fly `scenarios` with `rule` in `runtimes`; raises `ConformanceError` if any differs.

    Returns every comparison (the engine's own row included). `workdir` keeps the launches'
    run folders (default: a temporary folder, removed afterwards).
    """
    unknown = [r for r in runtimes if r not in RUNTIMES]
    if unknown:
        raise ValueError(f"unknown runtime {', '.join(unknown)}; choose from {', '.join(RUNTIMES)}")
    override = ParamOverrides(table={"avoidance": rule}, source="check_rule")
    results: list[Comparison] = []
    with tempfile.TemporaryDirectory(prefix="zenswarm-conformance-") as tmp:
        base = Path(workdir) if workdir is not None else Path(tmp)
        for path in scenarios:
            scenario = load_scenario(path, override)
            results += fly_everywhere(scenario, runtimes, base / scenario.name)
    bad = [c for c in results if not c.bit_equal]
    if bad:
        raise ConformanceError("\n".join(c.line() for c in bad))
    return results


def fly_everywhere(scenario: Scenario, runtimes: Sequence[str], workdir: Path) -> list[Comparison]:
    """`scenario` (read from its file, `scenario.source`, by the launch) in each runtime, compared."""
    reference = simulate(scenario).position
    out = [_compare(scenario.name, "engine", reference, reference)]
    for runtime in runtimes:
        if runtime == "engine":
            continue
        got = _FLY[runtime](scenario, workdir)
        out.append(_compare(scenario.name, runtime, got, reference))
    return out


def _batched(scenario: Scenario, _workdir: Path) -> F64:
    p = scenario.params
    neighbour = p.with_overrides({"w1": p.w1 * 0.5, "w3": p.w3 * 2.0}, source="check_rule")
    trajectories = run_blocks([(scenario, neighbour), (scenario, p)])
    return trajectories[1].position


def _agents(scenario: Scenario, _workdir: Path) -> F64:
    return fly_in_memory(scenario)


def _launch(scenario: Scenario, workdir: Path) -> F64:
    workdir.mkdir(parents=True, exist_ok=True)
    params = workdir / "params.toml"
    params.write_text(
        params_toml(scenario.params, ["check_rule: the parameters under test"]), encoding="utf-8"
    )
    out = workdir / "launch"
    cmd = [sys.executable, "-m", "zenswarm.cli", "launch", scenario.source, "--params", str(params)]
    cmd += ["--out", str(out), "--no-plots", "--mode", "lockstep", "--force"]  # (its own folder)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=LAUNCH_TIMEOUT_S, env=env, check=False)
    if done.returncode != 0:
        raise ConformanceError(
            f"{scenario.name}: the launch failed ({done.returncode}): {done.stderr.strip()}"
        )
    return read_trajectory(out / "trajectory.npz").position


_FLY = {"batched": _batched, "agents": _agents, "launch": _launch}


def _compare(name: str, runtime: str, got: F64, expected: F64) -> Comparison:
    if got.shape != expected.shape:
        detail = f"{got.shape[0] - 1} steps, the engine flew {expected.shape[0] - 1}"
        return Comparison(name, runtime, got.shape[0] - 1, float("inf"), False, detail)
    diff = np.abs(got - expected)
    worst = float(np.nanmax(diff)) if np.isfinite(diff).any() else 0.0
    equal = bool(np.array_equal(got, expected, equal_nan=True))
    return Comparison(
        name, runtime, got.shape[0] - 1, worst, equal, "" if equal else f"max |Δ| {worst:.3g} m"
    )
