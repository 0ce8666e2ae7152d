"""Scenario files (TOML): swarms, UAVs, run settings; validated on load.

Schema (units SI, frame as in `zenswarm.model`)::

    name = "paper-1-head-on"        # required
    description = "..."             # optional
    dt = 0.1                        # s
    t_max = 250.0                   # s
    d0 = 15.0                       # m, the safe distance (formerly `safe_distance`, still read)
    seed = 0                        # optional; seeds the communication model (default 0)
    [params]                        # optional overrides, keys of docs/spec/model.md §7
    [comm]                          # optional link conditions (`zenswarm.comm.CommParams`)
    delay = 1.0                     # s; also delay_jitter, loss, loss_ratio, loss_distance,
                                    # range, noise, velocity_noise, period, prediction, timeout
    [[swarm]]
    label = "A"                     # required, unique
    uav_type = "fixed_wing"         # fixed_wing | quadrotor
    target = [1000.0, -8.7, 0.0]    # m
    [[swarm.uav]]
    id = "uav1"                     # required, unique in the scenario
    position = [200.0, -17.3, 10.0] # m
    velocity = [5.0, 0.0, 0.0]      # m/s

Every error is a `ScenarioError` whose message names the file, the field and the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

from zenswarm.bounds import (
    Coordinate,
    Distance,
    Duration,
    Finite,
    Name,
    Seed,
    TimeStep,
    hint,
    where_and_what,
)
from zenswarm.comm import CommParams
from zenswarm.files import read_input
from zenswarm.model import Fleet, canonical_order
from zenswarm.params import ParamOverrides, Params, ParamsError, load_params, params_from_dict

UavType = Literal["fixed_wing", "quadrotor"]
Vec3 = tuple[float, float, float]
Point3 = tuple[Coordinate, Coordinate, Coordinate]
Velocity3 = tuple[Finite, Finite, Finite]

# Run-level keys that belong at the scenario's top level, not in its [params] table.
_TOP_LEVEL_ONLY = ("dt", "t_max", "d0")
OLD_D0 = "safe_distance"
"""The former name of the top-level `d0`: still read, with a note (`Scenario.notes`)."""


class ScenarioError(ValueError):
    """A scenario file is malformed."""


class UavSpec(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    id: Name
    position: Point3
    velocity: Velocity3


class SwarmSpec(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    label: Name
    target: Point3
    uav: list[UavSpec]
    uav_type: UavType = "fixed_wing"


class ScenarioFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    name: Name
    swarm: list[SwarmSpec]
    description: Annotated[str, msgspec.Meta(max_length=10_000)] = ""
    dt: TimeStep = 0.1
    t_max: Duration = 250.0
    d0: Distance | None = None
    safe_distance: Distance | None = None
    seed: Seed | None = None
    params: dict[str, Any] = msgspec.field(default_factory=dict)
    comm: CommParams = CommParams()


@dataclass(frozen=True, slots=True)
class Uav:
    """Static facts and initial state of one UAV, as its own process knows them."""

    id: str
    swarm: str
    uav_type: UavType
    target: Vec3
    position: Vec3
    velocity: Vec3


@dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario: UAVs in canonical order and the merged model parameters."""

    name: str
    description: str
    params: Params
    uavs: tuple[Uav, ...]
    seed: int | None = None
    source: str = "<memory>"
    comm: CommParams = field(default_factory=CommParams)
    """Link conditions of the distributed decisions (perfect by default)."""
    notes: tuple[str, ...] = ()
    """What the file should change though it is valid (a deprecated key), for the CLI to print."""

    @property
    def comm_seed(self) -> int:
        """The seed of the communication model: the scenario's `seed`, else 0."""
        return 0 if self.seed is None else self.seed

    def with_comm(self, comm: CommParams, seed: int | None) -> Scenario:
        """A copy with these link conditions and seed."""
        return replace(self, comm=comm, seed=seed)

    @property
    def ids(self) -> list[str]:
        return [u.id for u in self.uavs]

    @property
    def labels(self) -> list[str]:
        """Swarm labels in sorted order; a label's index is its integer swarm code."""
        return sorted({u.swarm for u in self.uavs})

    def fleet(self) -> Fleet:
        """The initial state as a `Fleet` (canonical order)."""
        code = {label: n for n, label in enumerate(self.labels)}
        return Fleet(
            pos=np.array([u.position for u in self.uavs], dtype=np.float64).reshape(-1, 3),
            vel=np.array([u.velocity for u in self.uavs], dtype=np.float64).reshape(-1, 3),
            swarm=np.array([code[u.swarm] for u in self.uavs], dtype=np.int64),
            goal=np.array([u.target for u in self.uavs], dtype=np.float64).reshape(-1, 3),
            fixed_wing=np.array([u.uav_type == "fixed_wing" for u in self.uavs], dtype=np.bool_),
        )

    def with_params(self, params: Params) -> Scenario:
        return replace(self, params=params)

    def jittered(self, amplitude: float, seed: int) -> Scenario:
        """A copy with initial positions jittered uniformly by ±`amplitude` m per axis (A6)."""
        rng = np.random.default_rng(seed)
        moved = []
        for u in self.uavs:
            dx = rng.uniform(-amplitude, amplitude, 3)
            pos = (u.position[0] + dx[0], u.position[1] + dx[1], u.position[2] + dx[2])
            moved.append(Uav(u.id, u.swarm, u.uav_type, u.target, pos, u.velocity))
        return replace(self, uavs=tuple(moved), seed=seed)


def load_scenario(path: str | Path, overrides: ParamOverrides | None = None) -> Scenario:
    """Read and validate a scenario file; `overrides` (e.g. from `--params`) win over its own."""
    path = Path(path)
    raw = read_input(path, ScenarioError)
    return parse_scenario(raw, source=str(path), overrides=overrides)


def load_run_scenario(path: str | Path, params_path: str | Path | None = None) -> Scenario:
    """The validated scenario at `path` with the overrides file `params_path` (`--params`) applied.

    Raises `ScenarioError` or `ParamsError`; reporting them is the caller's job.
    """
    overrides = load_params(params_path) if params_path is not None else None
    return load_scenario(path, overrides)


def packaged_scenario(name: str, overrides: ParamOverrides | None = None) -> Scenario:
    """The scenario `name` (e.g. "paper-1") shipped in the package (`scenarios/*.toml` of the repository).

    Read through `importlib.resources`, so it works from a wheel as from a checkout.
    """
    ref = resources.files("zenswarm").joinpath("scenarios").joinpath(f"{name}.toml")
    if not ref.is_file():
        raise ScenarioError(f"no packaged scenario {name!r}")
    return parse_scenario(ref.read_bytes(), source=str(ref), overrides=overrides)


def parse_scenario(
    raw: bytes | str, *, source: str = "<memory>", overrides: ParamOverrides | None = None
) -> Scenario:
    """Validate scenario TOML text; errors name `source`, the field and the problem."""
    try:
        doc = msgspec.toml.decode(raw, type=ScenarioFile)
    except msgspec.ValidationError as exc:
        raise ScenarioError(f"{source}: {_field_message(exc)}{hint(str(exc), ScenarioFile)}") from None
    except msgspec.DecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML ({exc})") from None
    return _validate(doc, source, overrides)


def _field_message(exc: msgspec.ValidationError) -> str:
    field, what = where_and_what(str(exc))
    return f"field `{field}`: {what}" if field else what


def _validate(doc: ScenarioFile, source: str, overrides: ParamOverrides | None) -> Scenario:
    def fail(field: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{source}: field `{field}`: {problem}")

    if not doc.name.strip():
        raise fail("name", "must not be empty")
    notes: list[str] = []
    if doc.d0 is not None and doc.safe_distance is not None:
        raise fail(OLD_D0, f"`{OLD_D0}` is the former name of `d0`: give `d0` only")
    d0 = doc.d0 if doc.d0 is not None else doc.safe_distance if doc.safe_distance is not None else 15.0
    if doc.safe_distance is not None:
        notes.append(f"{source}: `{OLD_D0}` is the former name of `d0`; write `d0 = {d0!r}`")
    for key, value in (("dt", doc.dt), ("t_max", doc.t_max), ("d0", d0)):
        if not math.isfinite(value) or value <= 0:
            raise fail(key, f"must be a finite number > 0, got {value!r}")
    for key in _TOP_LEVEL_ONLY:
        if key in doc.params:
            raise fail(f"params.{key}", f"set it once, as the top-level `{key}`")
    if not doc.swarm:
        raise fail("swarm", "at least one [[swarm]] is required")
    table = {"dt": doc.dt, "t_max": doc.t_max, "d0": d0, **doc.params}
    try:
        params = params_from_dict(table, source="")
    except ParamsError as exc:
        raise ScenarioError(f"{source}: [params]{exc}") from None
    if overrides is not None:
        params = params.with_overrides(overrides.table, source=overrides.source)

    labels: set[str] = set()
    ids: set[str] = set()
    uavs: list[Uav] = []
    for s, swarm in enumerate(doc.swarm):
        where = f"swarm[{s}]"
        if not swarm.label.strip():
            raise fail(f"{where}.label", "must not be empty")
        if swarm.label in labels:
            raise fail(f"{where}.label", f"duplicate swarm label {swarm.label!r}")
        labels.add(swarm.label)
        _check_vec(fail, f"{where}.target", swarm.target)
        if not swarm.uav:
            raise fail(f"{where}.uav", f"swarm {swarm.label!r} has no [[swarm.uav]]")
        for u, uav in enumerate(swarm.uav):
            at = f"{where}.uav[{u}]"
            if not uav.id.strip():
                raise fail(f"{at}.id", "must not be empty")
            if uav.id in ids:
                raise fail(f"{at}.id", f"duplicate UAV id {uav.id!r}")
            ids.add(uav.id)
            _check_vec(fail, f"{at}.position", uav.position)
            _check_vec(fail, f"{at}.velocity", uav.velocity)
            _check_velocity(fail, f"{at}.velocity", uav.velocity, swarm.uav_type, params)
            uavs.append(Uav(uav.id, swarm.label, swarm.uav_type, swarm.target, uav.position, uav.velocity))
    order = canonical_order([u.id for u in uavs])
    return Scenario(
        name=doc.name,
        description=doc.description,
        params=params,
        uavs=tuple(uavs[n] for n in order),
        seed=doc.seed,
        source=source,
        comm=doc.comm,
        notes=tuple(notes),
    )


def _check_velocity(fail: Any, field: str, vel: Vec3, uav_type: UavType, p: Params) -> None:
    speed = math.hypot(*vel)
    if speed < 1e-6:
        raise fail(field, "must not be zero (the heading is undefined)")
    if uav_type == "fixed_wing" and abs(speed - p.v0) > 0.01 * p.v0:
        raise fail(
            field, f"a fixed_wing UAV flies at v0 = {p.v0} m/s, this velocity's speed is {speed:.3f} m/s"
        )
    if uav_type == "quadrotor" and speed > 1.01 * p.v0:
        raise fail(field, f"speed {speed:.3f} m/s exceeds the quadrotor speed cap v0 = {p.v0} m/s")
    pitch = math.asin(max(-1.0, min(1.0, vel[2] / speed)))
    if not p.pitch_min - 1e-9 <= pitch <= p.pitch_max + 1e-9:
        band = f"[pitch_min, pitch_max] = [{p.pitch_min}, {p.pitch_max}]"
        raise fail(field, f"pitch {pitch:.3f} rad is outside {band}")


def _check_vec(fail: Any, field: str, vec: Vec3) -> None:
    if not all(math.isfinite(c) for c in vec):
        raise fail(field, f"must be finite numbers, got {list(vec)!r}")
