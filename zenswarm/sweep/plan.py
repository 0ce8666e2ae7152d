"""The sweep file and its resolved plan: every (scene, seed, grid point) run, validated before any runs.

Sweep file (TOML; paths relative to the file)::

    description = "..."                      # optional
    scenarios = ["../paper-*.toml", "x.toml"]  # scenario files or globs (sorted; a glob must match)
    battery = { count = 50, seed = 7 }       # optional: generated encounters (zenswarm.battery)
    seeds = [0, 1, 2]                        # run seeds, default [0]
    runtime = "engine"                       # engine (default) | launch (zenswarm launch per run)
    mode = "lockstep"                        # launch only: lockstep (default) | realtime
    rate = 1.0                               # launch only, realtime: sim seconds per wall second
    [params]                                 # optional overrides for every run (a --params table)
    t_max = 60.0
    [grid]                                   # each key a non-empty list of values, all crossed
    "avoidance" = ["paper", "vo"]            # the rule: its own parameters are kept if it is the
                                             # scene's rule, else that rule's defaults
    w1 = [200.0, 427.0]                      # any key of Params (docs/spec/model.md §7)
    "avoidance.m_on" = [0.5, 2.0]            # a parameter of the avoidance rule (dotted)
    delay = [0.0, 0.5]                       # a field of zenswarm.comm.CommParams: a [comm] override
    params = ["a.toml", "b.toml"]            # `--params` files (relative to the sweep file), applied
                                             # before the point's other keys
    [axes]                                   # optional: one key at a time, crossed with [grid]
    loss = [0.0, 0.1, 0.5]                   # each axis's values with every other axis at its first
    noise = [0.0, 1.0]                       # value: here 1 + 2 + 1 = 4 points (keys as in [grid])

`[grid]` and `[axes]` together need at least one key, and no key may be in both; results.csv has a
column per key of either.

A run's parameters are the scene's own, then `[params]`, then the grid point, applied as one
`--params` table (`Run.overrides`), so `zenswarm launch --params` of that table flies the same
parameters. A dotted key that is not a parameter of the rule a run flies (`avoidance.m_on` with
`vo`) does not apply to that run: its value is recorded as empty, and the points that differ only
in it are one run. The run seed is recorded per row and passed to the run as the scenario's
`seed`, which seeds the communication model (with perfect links the run does not depend on it);
a battery scene also records its own `scene_seed` (`zenswarm.battery.scene_seed`), a file its
`seed`. A comm key whose field may be unset (`range`, `timeout`, `loss_distance`) takes the string
"none" for unset (TOML has no null): `range = ["none", 100.0]`.

A run is identified by (scenario, seed, grid values): `Run.key`, which `results.csv` repeats.
Every error is a `SweepError` whose one-line message names the file and the field.
"""

from __future__ import annotations

import dataclasses
import glob
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from zenswarm.avoidance import RuleError, resolve
from zenswarm.battery import generate_battery
from zenswarm.bounds import MAX_RATE, Seed, explain, hint, where_and_what
from zenswarm.comm import CommParams
from zenswarm.files import read_input
from zenswarm.params import PARAM_NAMES, Params, ParamsError, load_params, merge_tables
from zenswarm.scenario import Scenario, ScenarioError, load_scenario

Runtime = Literal["engine", "launch"]
Mode = Literal["lockstep", "realtime"]
Value = str | int | float | bool


MAX_BATTERY = 100_000
"""The most encounters a sweep's `[battery]` may generate."""
MAX_RUNS = 1_000_000
"""The most runs a sweep may plan (scenes × grid points × seeds): beyond that it would never end."""


class SweepError(ValueError):
    """A sweep file is malformed or names something that does not exist (a one-line message)."""


class BatterySpec(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    count: Annotated[int, msgspec.Meta(ge=1, le=MAX_BATTERY)]
    seed: Seed


class SweepFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    grid: dict[str, Any] = msgspec.field(default_factory=dict)
    axes: dict[str, Any] = msgspec.field(default_factory=dict)
    scenarios: Annotated[list[str], msgspec.Meta(max_length=MAX_RUNS)] = msgspec.field(default_factory=list)
    battery: BatterySpec | None = None
    seeds: Annotated[list[Seed], msgspec.Meta(min_length=1, max_length=MAX_RUNS)] = msgspec.field(
        default_factory=lambda: [0]
    )
    runtime: Runtime = "engine"
    mode: Mode | None = None
    rate: Annotated[float, msgspec.Meta(gt=0, le=MAX_RATE)] | None = None
    params: dict[str, Any] = msgspec.field(default_factory=dict)
    description: Annotated[str, msgspec.Meta(max_length=10_000)] = ""


@dataclass(frozen=True, slots=True)
class Scene:
    """One scenario of the sweep, as loaded (its own parameters, before `[params]` and the grid)."""

    name: str
    source: str
    """The file as the sweep names it (relative to the sweep file), or `battery seed S scene I`."""
    scene_seed: int | None
    """A battery scene's `scene_seed(S, I)`; a file's own `seed`."""
    scenario: Scenario
    toml: str
    """The scenario's TOML text (what a launch flies)."""


@dataclass(frozen=True, slots=True)
class Run:
    """One run of the plan: a scene with a seed and a grid point."""

    scene: Scene
    seed: int
    values: dict[str, Value | None]
    """Grid key → value (None: a dotted key that does not apply to the rule this run flies)."""
    overrides: dict[str, Any]
    """The `--params` table applied over the scene's own parameters (`[params]` and the point)."""
    comm: dict[str, Any]
    """The `[comm]` overrides of the point (see `apply_comm`)."""
    scenario: Scenario
    """The scene with `params` and seed applied: what the engine flies."""

    @property
    def key(self) -> tuple[str, ...]:
        return run_key(self.scene.name, self.seed, [self.values[k] for k in self.values])


@dataclass(frozen=True, slots=True)
class Plan:
    path: Path
    file: SweepFile
    keys: tuple[str, ...]
    grid: dict[str, list[Value]]
    """Each grid key's values, normalised to the parameter's type (200 → 200.0 for a float)."""
    scenes: tuple[Scene, ...]
    runs: tuple[Run, ...]
    points: int
    """Grid points (product of the `[grid]` value counts × the `[axes]` points), before dropping
    keys that do not apply."""

    @property
    def mode(self) -> Mode:
        return self.file.mode or "lockstep"

    def describe(self) -> dict[str, Any]:
        """The resolved plan, JSON-ready (DIR/sweep.json)."""
        f = self.file
        return {
            "sweep": str(self.path),
            "description": f.description,
            "runtime": f.runtime,
            "mode": self.mode if f.runtime == "launch" else None,
            "rate": f.rate,
            "seeds": f.seeds,
            "battery": None if f.battery is None else msgspec.to_builtins(f.battery),
            "params": f.params,
            "grid": self.grid,
            "axes": list(self.file.axes),
            "grid_points": self.points,
            "scenes": [
                {
                    "name": s.name,
                    "source": s.source,
                    "scene_seed": s.scene_seed,
                    "n_uavs": len(s.scenario.uavs),
                    "t_max_s": s.scenario.params.t_max,
                    "rule": s.scenario.params.avoidance.rule,
                }
                for s in self.scenes
            ],
            "runs": [
                {
                    "scenario": r.scene.name,
                    "seed": r.seed,
                    "values": r.values,
                    "overrides": r.overrides,
                    "comm": r.comm,
                }
                for r in self.runs
            ],
        }


def format_value(value: Value | None) -> str:
    """A grid value or metric as results.csv writes it (floats as their shortest repr; None empty)."""
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def run_key(scenario: str, seed: int | str, values: list[Value | None] | list[str]) -> tuple[str, ...]:
    """The identity of a run: scenario, seed and the grid values, as strings of results.csv."""
    return (scenario, str(seed), *(v if isinstance(v, str) else format_value(v) for v in values))


# --- the comm seam ---------------------------------------------------------------------------------

COMM_KEYS: frozenset[str] = frozenset(f.name for f in msgspec.structs.fields(CommParams))
"""Grid keys that set the communication model (`[comm]`) rather than the parameters."""


def apply_comm(scenario: Scenario | None, table: dict[str, Any], source: str) -> Scenario | None:
    """`scenario` with `table` over its own `[comm]` conditions (validated: errors name `source`).

    With `scenario=None` only the values are checked. A value "none" unsets the field.
    """
    if not table:
        return scenario
    own = CommParams() if scenario is None else scenario.comm
    table = {k: None if v == "none" else v for k, v in table.items()}
    try:
        comm = msgspec.convert({**msgspec.structs.asdict(own), **table}, CommParams, strict=False)
    except (msgspec.ValidationError, ValueError) as exc:
        raise SweepError(f"{source}: comm: {explain(_one_line(exc))}") from None
    return None if scenario is None else dataclasses.replace(scenario, comm=comm)


# --- loading ---------------------------------------------------------------------------------------


def load_sweep(path: str | Path) -> Plan:
    """Read, validate and resolve a sweep file; raises `SweepError` (one line, naming file and field)."""
    path = Path(path)
    raw = read_input(path, SweepError)
    try:
        doc = msgspec.toml.decode(raw, type=SweepFile)
    except msgspec.ValidationError as exc:
        raise SweepError(f"{path}: {_field_message(exc)}{hint(_one_line(exc), SweepFile)}") from None
    except msgspec.DecodeError as exc:
        raise SweepError(f"{path}: not valid TOML ({_one_line(exc)})") from None
    return resolve_plan(doc, path)


def resolve_plan(doc: SweepFile, path: Path) -> Plan:
    """The plan of a decoded sweep file (`path` locates its relative scenario paths and names errors)."""

    def fail(field: str, problem: str) -> SweepError:
        return SweepError(f"{path}: field `{field}`: {problem}")

    if doc.runtime != "launch":
        for key in ("mode", "rate"):
            if getattr(doc, key) is not None:
                raise fail(key, 'only with runtime = "launch"')
    if doc.rate is not None and doc.mode != "realtime":
        raise fail("rate", 'only with mode = "realtime"')
    if len(set(doc.seeds)) != len(doc.seeds):
        raise fail("seeds", f"duplicate seeds in {doc.seeds}")
    scenes = _scenes(doc, path, fail)
    try:
        Params().with_overrides(doc.params, source="")
    except ParamsError as exc:
        raise SweepError(f"{path}: field `params`{_one_line(exc)}") from None
    files: dict[str, dict[str, Any]] = {}
    grid = _grid(doc.grid, "grid", doc, path, fail, files)
    axes = _grid(doc.axes, "axes", doc, path, fail, files)
    if not grid and not axes:
        raise fail("grid", "empty: give at least one key with a list of values")
    for key in axes:
        if key in grid:
            raise fail(f"axes.{key}", "is also a [grid] key")
    keys = (*grid, *axes)
    runs: list[Run] = []
    seen: set[tuple[str, ...]] = set()
    axis_points = 1 + sum(len(v) - 1 for v in axes.values()) if axes else 1
    n_points = math.prod(len(grid[k]) for k in grid) * axis_points
    if len(scenes) * n_points * len(doc.seeds) > MAX_RUNS:
        raise fail(
            "grid",
            f"{len(scenes)} scenes x {n_points} grid points x {len(doc.seeds)} seeds is more than"
            f" {MAX_RUNS} runs",
        )
    points = [(*g, *a) for g in _product(list(grid.values())) for a in _one_at_a_time(list(axes.values()))]
    grid = {**grid, **axes}
    comm = COMM_KEYS
    for scene in scenes:
        base = scene.scenario.params.with_overrides(doc.params, source=f"{path}: params")
        for point in points:
            values = dict(zip(keys, point, strict=True))
            table, applied, comm_table = _point_table(values, base, comm, files)
            where = f"{path}: {scene.name} at " + ", ".join(
                f"{k} = {format_value(v)}" for k, v in applied.items()
            )
            overrides = merge_tables(doc.params, table)
            try:
                params = scene.scenario.params.with_overrides(overrides, source=where)
            except ParamsError as exc:
                raise SweepError(_one_line(exc)) from None
            scenario = apply_comm(scene.scenario.with_params(params), comm_table, where)
            assert scenario is not None
            for seed in doc.seeds:
                run = Run(
                    scene=scene,
                    seed=seed,
                    values=applied,
                    overrides=overrides,
                    comm=comm_table,
                    scenario=dataclasses.replace(scenario, seed=seed),
                )
                if run.key not in seen:
                    seen.add(run.key)
                    runs.append(run)
    return Plan(path, doc, keys, grid, tuple(scenes), tuple(runs), len(points))


def _scenes(doc: SweepFile, path: Path, fail: Any) -> list[Scene]:
    if not doc.scenarios and doc.battery is None:
        raise fail("scenarios", "no scenes: give scenario files or a battery")
    scenes: list[Scene] = []
    for n, pattern in enumerate(doc.scenarios):
        field = f"scenarios[{n}]"
        full = path.parent / pattern
        if glob.has_magic(pattern):
            matches = sorted(Path(p) for p in glob.glob(str(full)))
            if not matches:
                raise fail(field, f"{pattern!r} matches no file")
        elif not full.is_file():
            raise fail(field, f"{pattern!r}: no such file ({full})")
        else:
            matches = [full]
        for file in matches:
            try:
                sc = load_scenario(file)
            except ScenarioError as exc:
                raise SweepError(f"{path}: field `{field}`: {_one_line(exc)}") from None
            shown = Path(pattern).parent / file.name if glob.has_magic(pattern) else Path(pattern)
            scenes.append(Scene(sc.name, shown.as_posix(), sc.seed, sc, file.read_text(encoding="utf-8")))
    if doc.battery is not None:
        for index, enc in enumerate(generate_battery(doc.battery.count, doc.battery.seed)):
            source = f"battery seed {doc.battery.seed} scene {index}"
            scenes.append(Scene(enc.name, source, enc.seed, enc.scenario, enc.toml))
    names: dict[str, str] = {}
    for s in scenes:
        if s.name in names:
            raise fail("scenarios", f"two scenes are named {s.name!r} ({names[s.name]} and {s.source})")
        names[s.name] = s.source
    return scenes


def _grid(
    table: dict[str, Any], name: str, doc: SweepFile, path: Path, fail: Any, files: dict[str, dict[str, Any]]
) -> dict[str, list[Value]]:
    """Each key of the `[grid]` or `[axes]` `table` checked (a Params key, `avoidance.<rule
    parameter>`, a comm key or `params`), then its values validated one by one and normalised to
    the parameter's type; a `params` file's table goes into `files`, by the value naming it."""
    comm = COMM_KEYS
    rules = _rules_flown(doc)
    grid: dict[str, list[Value]] = {}
    for key, raw in table.items():
        field = f"{name}.{key}"
        problem = _key_problem(key, rules, comm)
        if problem:
            raise fail(field, problem)
        if not isinstance(raw, list):
            raise fail(field, f"must be a list of values, got {type(raw).__name__}")
        if not raw:
            raise fail(field, "empty list: give at least one value")
        values: list[Value] = []
        for i, value in enumerate(raw):
            if isinstance(value, dict | list) or not isinstance(value, Value):
                raise fail(f"{field}[{i}]", f"must be a number, string or boolean, got {value!r}")
            if isinstance(value, float) and not math.isfinite(value):
                raise fail(f"{field}[{i}]", f"must be finite, got {value!r}")
            if key == "params":
                if not isinstance(value, str):
                    raise fail(f"{field}[{i}]", f"a --params file, got {value!r}")
                try:
                    files[value] = load_params(path.parent / value).table
                except ParamsError as exc:
                    raise fail(f"{field}[{i}]", _one_line(exc)) from None
                values.append(value)
                continue
            try:
                values.append(_converted(key, value, rules, comm))
            except ParamsError as exc:
                raise fail(f"{field}[{i}]", _one_line(exc).lstrip(": ")) from None
        if len({format_value(v) for v in values}) != len(values):
            raise fail(field, f"duplicate values in {raw}")
        grid[key] = values
    return grid


def _key_problem(key: str, rules: set[str], comm: frozenset[str]) -> str | None:
    """Why `key` cannot be a grid key, or None."""
    if key in ("avoidance", "params") or key in PARAM_NAMES or key in comm:
        return None
    if key.startswith("avoidance."):
        name = key.removeprefix("avoidance.")
        if name != "rule" and any(name in _rule_fields(r) for r in rules):
            return None
        flown = ", ".join(sorted(rules))
        return f"`{name}` is not a parameter of the avoidance rules this sweep may fly ({flown})"
    if "." in key:
        return "only the `avoidance` table has dotted keys (`avoidance.<rule parameter>`)"
    return "not a parameter (model.md §7, or `avoidance.<rule parameter>`) nor a comm key"


def _converted(key: str, value: Value, rules: set[str], comm: frozenset[str]) -> Value:
    """`value` validated for `key` and converted to its parameter's type; raises ParamsError."""
    if key == "avoidance":
        if not isinstance(value, str):
            raise ParamsError(f"an avoidance rule name, got {value!r}")
        rule: str = Params().with_overrides({"avoidance": value}, source="").avoidance.rule
        return rule
    if key.startswith("avoidance."):
        name = key.removeprefix("avoidance.")
        owner = next(r for r in sorted(rules) if name in _rule_fields(r))
        p = Params().with_overrides({"avoidance": {"rule": owner, name: value}}, source="")
        converted: Value = getattr(p.avoidance, name)
        return converted
    if key in PARAM_NAMES:
        converted = getattr(Params().with_overrides({key: value}, source=""), key)
        return converted
    return value  # a comm key: validated by apply_comm, per run


def _rules_flown(doc: SweepFile) -> set[str]:
    """Every rule a run of this sweep may fly: the grid's, the `[params]`' and the shipped ones
    (the scenes' own rules are among these or plug-ins, whose parameters are checked per run)."""
    from zenswarm.avoidance import BUILTIN

    rules = set(BUILTIN)
    for value in doc.grid.get("avoidance", []) if isinstance(doc.grid.get("avoidance"), list) else []:
        if isinstance(value, str):
            rules.add(value)
    own = doc.params.get("avoidance")
    if isinstance(own, str):
        rules.add(own)
    elif isinstance(own, dict) and isinstance(own.get("rule"), str):
        rules.add(own["rule"])
    return rules


def _rule_fields(rule: str) -> frozenset[str]:
    try:
        return frozenset(f.name for f in msgspec.structs.fields(resolve(rule).params))
    except RuleError:
        return frozenset()


def _point_table(
    values: dict[str, Value], base: Params, comm: frozenset[str], files: dict[str, dict[str, Any]]
) -> tuple[dict[str, Any], dict[str, Value | None], dict[str, Any]]:
    """A grid point as (params table, the values that apply, comm table) for a scene whose
    parameters (with `[params]`) are `base`; `files`: the tables of the `params` files."""
    table: dict[str, Any] = {}
    comm_table: dict[str, Any] = {}
    if "params" in values:
        table = dict(files[str(values["params"])])
        base = base.with_overrides(table, source="")
    for key, value in values.items():
        if key in comm and key not in PARAM_NAMES:
            comm_table[key] = value
        elif "." not in key and key not in ("avoidance", "params"):
            table[key] = value
    rule = str(values.get("avoidance", base.avoidance.rule))
    fields = _rule_fields(rule)
    applied: dict[str, Value | None] = {}
    rule_table: dict[str, Any] = {}
    for key, value in values.items():
        name = key.removeprefix("avoidance.")
        if key.startswith("avoidance.") and name not in fields:
            applied[key] = None
            continue
        applied[key] = value
        if key.startswith("avoidance."):
            rule_table[name] = value
    if "avoidance" in values or rule_table:
        table = merge_tables(table, {"avoidance": {"rule": rule, **rule_table}})
    return table, applied, comm_table


def _product(lists: list[list[Value]]) -> list[tuple[Value, ...]]:
    out: list[tuple[Value, ...]] = [()]
    for values in lists:
        out = [(*head, v) for head in out for v in values]
    return out


def _one_at_a_time(lists: list[list[Value]]) -> list[tuple[Value, ...]]:
    """The base point (every first value), then each list's other values, one list at a time."""
    base = tuple(values[0] for values in lists)
    out = [base]
    for i, values in enumerate(lists):
        out += [(*base[:i], v, *base[i + 1 :]) for v in values[1:]]
    return out


def _field_message(exc: msgspec.ValidationError) -> str:
    field, what = where_and_what(_one_line(exc))
    unknown = re.fullmatch(r"Object contains unknown field `([^`]+)`", what)
    if unknown is not None:
        inside = SweepFile if not field else BatterySpec if field == "battery" else None
        known = "" if inside is None else f" (known: {', '.join(sorted(inside.__struct_fields__))})"
        return f"field `{'.'.join(filter(None, (field, unknown.group(1))))}`: unknown field{known}"
    return f"field `{field}`: {what}" if field else what


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())
