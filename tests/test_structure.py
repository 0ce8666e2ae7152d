"""Structural rules: the model stays pure, zenoh stays behind one seam, packages are ours."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPO

PURE = ["zenswarm.model", "zenswarm.params", "zenswarm.scenario", "zenswarm.engine", "zenswarm.trajectory"]
HEAVY = ["zenoh", "asyncio", "matplotlib", "cma", "tqdm"]


@pytest.mark.parametrize("module", PURE)
def test_pure_modules_import_no_io_runtime(module):
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{module} pulls in {out.stdout.strip()}"


def test_only_the_bus_imports_zenoh():
    offenders = []
    for path in REPO.glob("**/*.py"):
        rel = path.relative_to(REPO)
        if rel.parts[0] in {".venv", "tests", "benchmarks", "docs"} or rel.as_posix() == "zenswarm/bus.py":
            continue
        lines = [line.strip() for line in path.read_text().splitlines()]
        if any(line.startswith(("import zenoh", "from zenoh")) for line in lines):
            offenders.append(rel.as_posix())
    assert offenders == []


def test_only_analysis_plots_import_matplotlib_at_top_level():
    for path in REPO.glob("**/*.py"):
        rel = path.relative_to(REPO)
        if rel.parts[0] in {".venv", "tests", "docs", "build"}:
            continue
        for line in path.read_text().splitlines():
            if line.startswith(("import matplotlib", "from matplotlib")):
                assert rel.as_posix() in {
                    "analysis/plots.py",
                    "zenswarm/analysis/plots.py",
                    "zenswarm/optimize/convergence.py",
                }, rel


def test_packages_resolve_to_this_repository():
    import zenswarm
    import zenswarm.agents
    import zenswarm.analysis
    import zenswarm.broker_config
    import zenswarm.sim_clock

    for pkg in (zenswarm.agents, zenswarm.analysis, zenswarm.broker_config, zenswarm.sim_clock, zenswarm):
        assert pkg.__file__ is not None and REPO in Path(pkg.__file__).parents
