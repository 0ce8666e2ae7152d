"""Helpers shared by the subcommands: loading a scenario with `--params`, reporting bad input."""

from __future__ import annotations

import sys
from pathlib import Path

from zenswarm.params import ParamsError, load_params
from zenswarm.scenario import Scenario, ScenarioError, load_scenario


def load_run_scenario(path: Path, params_path: Path | None, prog: str = "zenswarm") -> Scenario | None:
    """The validated scenario with `--params` applied, or None after printing the error to stderr.

    `prog` starts the error line (`zenswarm: error: …`, or a service's name such as `recorder`).
    """
    try:
        overrides = load_params(params_path) if params_path is not None else None
        return load_scenario(path, overrides)
    except (ScenarioError, ParamsError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return None
