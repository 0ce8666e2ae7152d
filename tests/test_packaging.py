"""The distribution: one top-level name, `zenswarm`, holding every module and the data files the code
reads (paper scenarios, zenoh configs, optimized parameters), found through importlib.resources.

The wheel is built from a copy of the package folders (the symlinks in zenswarm/ kept as symlinks,
as in a checkout), so the build never writes build/ or *.egg-info into the repository.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.helpers import REPO
from tests.test_structure import MODULES

DATA = [
    "zenswarm/scenarios/paper-1.toml",
    "zenswarm/scenarios/paper-2.toml",
    "zenswarm/scenarios/paper-3.toml",
    "zenswarm/scenarios/paper-4.toml",
    "zenswarm/broker_config/client.json5",
    "zenswarm/broker_config/router.json5",
    "zenswarm/optimize/optimized.toml",
]


def _copy_project(dest: Path) -> Path:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, dest / name)
    shutil.copytree(REPO / "zenswarm", dest / "zenswarm", symlinks=True, ignore=ignore)
    for link in (REPO / "zenswarm").iterdir():
        if link.is_symlink():  # the top-level folders the package links to
            target = link.resolve()
            shutil.copytree(target, dest / target.relative_to(REPO), ignore=ignore)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("setuptools", minversion="77")
    src = _copy_project(tmp_path_factory.mktemp("src"))
    out = tmp_path_factory.mktemp("dist")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out)]
    subprocess.run([*cmd, str(src)], check=True, capture_output=True)
    (path,) = out.glob("zenswarm-*.whl")
    return path


def test_the_wheel_installs_only_zenswarm(wheel: Path):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        (top_level,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        assert z.read(top_level).decode().split() == ["zenswarm"]
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"zenswarm"}


def test_the_wheel_holds_every_module_and_the_data_files(wheel: Path):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    modules = {n[:-3].removesuffix("/__init__").replace("/", ".") for n in names if n.endswith(".py")}
    assert modules == set(MODULES)
    assert [d for d in DATA if d not in names] == []


@pytest.fixture(scope="module")
def site(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel installed into a folder of its own (put on PYTHONPATH, ahead of the editable install)."""
    site = tmp_path_factory.mktemp("site")
    install = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target"]
    subprocess.run([*install, str(site), str(wheel)], check=True, capture_output=True)
    return site


def test_an_installed_wheel_reads_its_own_data(site: Path, tmp_path: Path):
    script = """
import importlib.util, sys
import zenswarm
from zenswarm import broker_config
from zenswarm.optimize.evaluation import OPTIMIZED
from zenswarm.scenario import packaged_scenario
site = sys.argv[1]
assert zenswarm.__file__.startswith(site), zenswarm.__file__
for n in (1, 2, 3, 4):
    source = packaged_scenario(f"paper-{n}").source
    assert source.startswith(site), source
assert str(OPTIMIZED).startswith(site) and OPTIMIZED.is_file(), OPTIMIZED
assert str(broker_config.path("client.json5")).startswith(site)
stray = [n for n in ("agents", "analysis", "sim_clock", "broker_config") if importlib.util.find_spec(n)]
assert stray == [], stray
print("ok")
"""
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, "-c", script, str(site)], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_evaluate_paper_runs_from_an_installed_wheel(site: Path, tmp_path: Path):
    """`zenswarm evaluate --scenes paper` outside the repository: the scenarios come from the wheel."""
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "zenswarm.cli", "evaluate", "--scenes", "paper", "--workers", "1"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "paper 1-4" in done.stdout


def _pins(name: str) -> dict[str, str]:
    lines = (REPO / name).read_text().splitlines()
    pins = [line.split("==") for line in lines if line and not line.startswith("#")]
    assert all(len(p) == 2 for p in pins), f"{name}: every line pins one exact version"
    return {canonicalize(p[0]): p[1] for p in pins}


def canonicalize(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def test_the_locks_pin_every_dependency_and_agree() -> None:
    """requirements.lock (scripts/paper) holds every run-time dependency and no dev tool;
    requirements-dev.lock (scripts/test) holds it all at the same versions, and the dev tools."""
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    runtime, dev = _pins("requirements.lock"), _pins("requirements-dev.lock")
    direct = {canonicalize(re.split(r"[<>=!~ ;\[]", r)[0]) for r in project["dependencies"]}
    tools = {
        canonicalize(re.split(r"[<>=!~ ;\[]", r)[0]) for r in project["optional-dependencies"]["dev"]
    } - {"zenswarm"}
    assert direct <= set(runtime) and not tools & set(runtime)
    assert tools <= set(dev)
    assert {k: dev[k] for k in runtime} == runtime
    assert "zenswarm" not in runtime and "zenswarm" not in dev


def test_the_main_job_installs_the_runtime_lock_and_the_tests_the_dev_lock() -> None:
    paper = (REPO / "scripts" / "paper").read_text()
    bootstrap = (REPO / "scripts" / "bootstrap").read_text()
    assert "scripts/bootstrap runtime\n" in paper
    assert "runtime) lock=requirements.lock" in bootstrap and "dev) lock=requirements-dev.lock" in bootstrap
    assert 'pip install -q -r "$lock"' in bootstrap and 'pip install -q --no-deps -e ".$extra"' in bootstrap
