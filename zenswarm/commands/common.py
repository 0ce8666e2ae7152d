"""Helpers shared by the subcommands: reporting bad input the CLI way."""

from __future__ import annotations

import sys
from pathlib import Path

from zenswarm.params import ParamsError
from zenswarm.scenario import Scenario, ScenarioError, load_run_scenario


def load_or_report(path: Path, params_path: Path | None) -> Scenario | None:
    """`zenswarm.scenario.load_run_scenario`, or None after printing `zenswarm: error: …` to stderr."""
    try:
        return load_run_scenario(path, params_path)
    except (ScenarioError, ParamsError) as exc:
        print(f"zenswarm: error: {exc}", file=sys.stderr)
        return None
