"""Structural rules over EVERY module of the `zenswarm` package, read with `ast` (nothing imported).

Each module is placed in exactly one layer of `LAYERS`, lowest first. A module may import its own
layer or a lower one; never a higher one, nor a layer of the same rank (siblings such as the
services and the optimizer stay independent). Every import counts: module level, inside functions
(lazy imports) and under `TYPE_CHECKING`. There is no import cycle between modules, nor between
packages (each subpackage taken as one unit, each top-level module as its own). zenoh is imported
by `zenswarm.bus` only; matplotlib by the two figure modules only.

A new module fails `test_every_module_is_placed` until it is added to `LAYERS`.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pytest

import zenswarm

# (layer, rank, modules), lowest first. Same rank, different layer: siblings, which must not import
# each other.
LAYERS: list[tuple[str, int, list[str]]] = [
    (
        "core",
        0,
        [
            "zenswarm",
            "zenswarm.bounds",
            "zenswarm.params",
            "zenswarm.vectors",
            "zenswarm.laws",
            "zenswarm.constraints",
            "zenswarm.arrival",
            "zenswarm.model",
            "zenswarm.comm",
            "zenswarm.avoidance",
            "zenswarm.avoidance.paper",
            "zenswarm.avoidance.vo",
            "zenswarm.scenario",
            "zenswarm.views",
            "zenswarm.kernel_layout",
            "zenswarm.kernels",
            "zenswarm.compiled",
            "zenswarm.engine",
            "zenswarm.trajectory",
            "zenswarm.messages",
            "zenswarm.keys",
            "zenswarm.battery",
            "zenswarm.lifecycle",
            "zenswarm.files",
            "zenswarm.access",
            "zenswarm.manifest",
            "zenswarm.progress",
            "zenswarm.cells",
            "zenswarm.airspace",
        ],
    ),
    ("transport", 1, ["zenswarm.broker_config", "zenswarm.bus"]),
    (
        "analysis",
        2,
        [
            "zenswarm.analysis",
            "zenswarm.analysis.fitness",
            "zenswarm.analysis.separation",
            "zenswarm.analysis.metrics",
            "zenswarm.analysis.running_metrics",
            "zenswarm.analysis.realtime",
            "zenswarm.analysis.plots",
            "zenswarm.analysis.outputs",
            "zenswarm.analysis.battery_run",
            "zenswarm.analysis.live",
            "zenswarm.analysis.timeseries",
        ],
    ),
    (
        "services",
        3,
        [
            "zenswarm.agents",
            "zenswarm.agents.__main__",
            "zenswarm.agents.logic",
            "zenswarm.agents.memory",
            "zenswarm.agents.shared",
            "zenswarm.agents.table",
            "zenswarm.agents.uav",
            "zenswarm.sim_clock",
            "zenswarm.sim_clock.__main__",
            "zenswarm.sim_clock.clock",
            "zenswarm.sim_clock.service",
            "zenswarm.analysis.recorder",
            "zenswarm.analysis.__main__",
            "zenswarm.router",
            "zenswarm.analysis.viewer",
        ],
    ),
    (
        "optimize",
        3,
        [
            "zenswarm.optimize",
            "zenswarm.optimize.space",
            "zenswarm.optimize.scenes",
            "zenswarm.optimize.batch",
            "zenswarm.optimize.batched_scoring",
            "zenswarm.optimize.objective",
            "zenswarm.optimize.config",
            "zenswarm.optimize.parallel",
            "zenswarm.optimize.checkpoint",
            "zenswarm.optimize.results",
            "zenswarm.optimize.runner",
            "zenswarm.optimize.convergence",
            "zenswarm.optimize.evaluation",
            "zenswarm.sweep",
            "zenswarm.sweep.plan",
            "zenswarm.sweep.execute",
            "zenswarm.sweep.figures",
        ],
    ),
    ("export", 3, ["zenswarm.export", "zenswarm.export.tables", "zenswarm.export.foxglove"]),
    (
        "cli",
        4,
        [
            "zenswarm.cli",
            "zenswarm.commands",
            "zenswarm.commands.common",
            "zenswarm.commands.battery",
            "zenswarm.commands.battery_run",
            "zenswarm.commands.simulate",
            "zenswarm.commands.launch",
            "zenswarm.commands.report",
            "zenswarm.commands.optimize",
            "zenswarm.commands.evaluate",
            "zenswarm.commands.check_rule",
            "zenswarm.commands.sweep",
            "zenswarm.commands.credentials",
            "zenswarm.commands.certs",
            "zenswarm.commands.params",
            "zenswarm.commands.airspace",
            "zenswarm.conformance",
            "zenswarm.launch",
            "zenswarm.launch.supervisor",
            "zenswarm.launch.secrets",
            "zenswarm.launch.certs",
            "zenswarm.commands.observe",
            "zenswarm.commands.echo",
            "zenswarm.commands.view",
            "zenswarm.commands.live",
            "zenswarm.commands.export",
            "zenswarm.commands.dump",
        ],
    ),
]

# third-party package → the only modules that may import it (at any depth)
RESTRICTED = {
    "zenoh": {"zenswarm.bus"},
    "numba": {"zenswarm.kernels"},  # the compiled step; the core stays importable without it
    "matplotlib": {"zenswarm.analysis.plots", "zenswarm.optimize.convergence", "zenswarm.sweep.figures"},
    "rerun": {"zenswarm.analysis.viewer"},
}
PURE = ["zenswarm.model", "zenswarm.params", "zenswarm.scenario", "zenswarm.engine", "zenswarm.trajectory"]
HEAVY = ["zenoh", "asyncio", "matplotlib", "cma", "tqdm"]

PACKAGE_DIR = Path(zenswarm.__file__).parent


@dataclass(frozen=True)
class Import:
    module: str
    target: str
    line: int
    type_only: bool = False
    """Under `if TYPE_CHECKING:`: it must point the right way, but is no run-time dependency."""


def discover(root: Path = PACKAGE_DIR) -> dict[str, Path]:
    """Every module of the package under `root` (following the symlinked service folders)."""
    found: dict[str, Path] = {}
    for folder, dirs, files in os.walk(root, followlinks=True):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        rel = Path(folder).relative_to(root)
        prefix = ".".join(("zenswarm", *rel.parts))
        for name in sorted(files):
            if name.endswith(".py"):
                stem = name[:-3]
                found[prefix if stem == "__init__" else f"{prefix}.{stem}"] = Path(folder) / name
    return found


def imports_of(module: str, path: Path, known: Iterable[str]) -> list[Import]:
    """Every import statement of `path`, resolved to a module of ours where it names one."""
    known = set(known)
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    typing_only = {
        id(inner)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
        for stmt in node.body
        for inner in ast.walk(stmt)
    }
    out = []
    for node in ast.walk(tree):
        type_only = id(node) in typing_only
        if isinstance(node, ast.Import):
            out += [Import(module, alias.name, node.lineno, type_only) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
                base = ".".join([*parts, base] if base else parts)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.append(Import(module, sub if sub in known else base, node.lineno, type_only))
    return out


MODULES = discover()
PLACED = {m: (layer, rank) for layer, rank, modules in LAYERS for m in modules}
IMPORTS = [i for m, p in MODULES.items() for i in imports_of(m, p, MODULES)]
OURS = [i for i in IMPORTS if i.target == "zenswarm" or i.target.startswith("zenswarm.")]
RUNTIME = [i for i in OURS if not i.type_only]


def owner(target: str) -> str:
    """The module of ours that `target` names (a `zenswarm.x.y` attribute path falls back to `x`)."""
    while target not in MODULES and "." in target:
        target = target.rpartition(".")[0]
    return target


def cycles(edges: Iterable[tuple[str, str]]) -> list[list[str]]:
    """The strongly connected components with more than one node, or a self-loop (Tarjan)."""
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def unit(module: str) -> str:
    """The package-level unit of a module: its top-level subpackage, or itself if a top-level module."""
    return ".".join(module.split(".")[:2])


def test_the_walk_sees_the_whole_package():
    assert len(MODULES) >= 50
    for name in ("zenswarm.agents.uav", "zenswarm.sim_clock.service", "zenswarm.analysis.recorder"):
        assert name in MODULES, f"{name} not found under {PACKAGE_DIR}"


def test_every_module_is_placed():
    missing = sorted(set(MODULES) - set(PLACED))
    assert missing == [], f"place these modules in a layer of tests/test_structure.py LAYERS: {missing}"


def test_every_placed_module_exists_once():
    names = [m for _layer, _rank, modules in LAYERS for m in modules]
    assert sorted(set(names) - set(MODULES)) == [], "LAYERS names modules that do not exist"
    assert len(names) == len(set(names)), "a module is placed in two layers"


def test_imports_point_down():
    wrong = []
    for imp in OURS:
        target = owner(imp.target)
        if imp.module not in PLACED or target not in PLACED:
            continue  # test_every_module_is_placed reports it
        (layer, rank), (to_layer, to_rank) = PLACED[imp.module], PLACED[target]
        if to_layer != layer and to_rank >= rank:
            wrong.append(f"{imp.module} ({layer}) line {imp.line} imports {target} ({to_layer})")
    assert wrong == []


def test_no_module_cycles():
    edges = [(i.module, owner(i.target)) for i in RUNTIME if owner(i.target) != i.module]
    assert cycles(edges) == []


def test_no_package_cycles():
    edges = [(unit(i.module), unit(owner(i.target))) for i in RUNTIME]
    assert cycles((a, b) for a, b in edges if a != b) == []


def test_cycle_finder_finds_a_cycle():
    assert cycles([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")]) == [["a", "b", "c"]]
    assert cycles([("a", "b"), ("b", "c")]) == []


@pytest.mark.parametrize("package", sorted(RESTRICTED))
def test_restricted_third_party_imports(package: str):
    offenders = {
        f"{i.module} line {i.line}"
        for i in IMPORTS
        if i.target.split(".")[0] == package and i.module not in RESTRICTED[package]
    }
    assert offenders == set()


def test_no_top_level_service_names_in_our_imports():
    stale = {"agents", "analysis", "sim_clock", "broker_config"}
    offenders = [f"{i.module} line {i.line}: {i.target}" for i in IMPORTS if i.target.split(".")[0] in stale]
    assert offenders == [], "import them as zenswarm.<name>"


@pytest.mark.parametrize("module", PURE)
def test_pure_modules_import_no_io_runtime(module):
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{module} pulls in {out.stdout.strip()}"
