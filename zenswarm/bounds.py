"""The vocabulary for declaring parameters: constrained numbers and names, and the search bounds of
`optimize`.

`Params`, every avoidance rule's parameter struct, `CommParams` and the scenario and sweep files
declare their fields with these, so a rule needs nothing from `zenswarm.params` at run time. Every
number read from a file or a flag is finite (NaN and ±inf are refused) and within `LIMIT`; fields
where a large value would make a run absurd declare a tighter upper bound of their own.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import msgspec
import msgspec.inspect as mi

LIMIT = 1e9
"""No number of a scenario, parameter, link-condition or sweep file is larger in magnitude: it
refuses NaN and ±inf (which JSON cannot carry, `null` in a recording's header) and 1e308."""

MAX_STEPS = 10_000_000
"""The most steps a run may take (t_max / dt): 10⁷ steps of the engine are hours; beyond that a
run (dt = 1e-300) would never end."""

MAX_COORDINATE = 1e7
"""Largest |coordinate| of a position or target [m] (10 000 km)."""

MAX_DISTANCE = 1e6
"""Largest distance parameter (d0, ranges, radii) [m]."""

MAX_SPEED = 1e3
"""Largest speed parameter [m/s]."""

MAX_DURATION = 1e6
"""Largest duration parameter (t_max, horizons, delays) [s]; `MAX_STEPS` bounds t_max / dt too."""

MAX_DT = 10.0
"""Largest time step [s]."""

MAX_SEED = 2**63 - 1
"""Seeds are in [0, 2⁶³ − 1] (numpy's generators refuse negative seeds)."""

MAX_RATE = 1e6
"""Largest realtime rate (sim seconds per wall second)."""

Finite = Annotated[float, msgspec.Meta(ge=-LIMIT, le=LIMIT)]
"""A finite float of magnitude ≤ `LIMIT`."""
Positive = Annotated[float, msgspec.Meta(gt=0, le=LIMIT)]
NonNegative = Annotated[float, msgspec.Meta(ge=0, le=LIMIT)]
Coordinate = Annotated[float, msgspec.Meta(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Distance = Annotated[float, msgspec.Meta(gt=0, le=MAX_DISTANCE)]
Speed = Annotated[float, msgspec.Meta(gt=0, le=MAX_SPEED)]
Duration = Annotated[float, msgspec.Meta(gt=0, le=MAX_DURATION)]
NonNegativeDuration = Annotated[float, msgspec.Meta(ge=0, le=MAX_DURATION)]
TimeStep = Annotated[float, msgspec.Meta(gt=0, le=MAX_DT)]
Angle = Annotated[float, msgspec.Meta(gt=0, le=math.pi)]
Seed = Annotated[int, msgspec.Meta(ge=0, le=MAX_SEED)]

NAME_PATTERN = r"^[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}$"
"""Names (scenario `name`, UAV ids, swarm labels, run ids): 1–64 of A–Z a–z 0–9 . _ -, not
starting with `.`; so a name is one path component that never leaves its folder (no `/`, `..`,
NUL) and one zenoh key chunk."""
Name = Annotated[str, msgspec.Meta(pattern=NAME_PATTERN)]

Scale = Literal["log", "linear"]


def name_problem(value: str) -> str | None:
    """Why `value` is not a safe name (`NAME_PATTERN`), or None if it is one."""
    if re.fullmatch(NAME_PATTERN.strip("^$"), value):
        return None
    shown = value if len(value) <= 40 else value[:40] + "…"
    return f"{shown!r} is not a safe name: 1-64 of A-Z a-z 0-9 . _ -, not starting with '.'"


def finite_problem(value: float, lo: float, hi: float) -> str | None:
    """Why `value` is not a finite number in [lo, hi], or None."""
    if not math.isfinite(value) or not lo <= value <= hi:
        return f"must be a finite number in [{lo:g}, {hi:g}], got {value!r}"
    return None


@dataclass(frozen=True, slots=True)
class Bound:
    """Search range of one parameter `optimize` may tune, in natural units; `unit` is for tables."""

    name: str
    lo: float
    hi: float
    scale: Scale
    unit: str
    why: str


_BOUND_MESSAGE = re.compile(r"Expected `float` (>=|<=|>|<) ")


def explain(message: str) -> str:
    """msgspec's message of a failed bound, saying that the number must be finite too
    ("Expected `float` <= 1e9" → "Expected a finite `float` <= 1e9": NaN and inf fail every bound)."""
    return _BOUND_MESSAGE.sub(lambda m: f"Expected a finite `float` {m.group(1)} ", message)


def where_and_what(message: str) -> tuple[str, str]:
    """A msgspec validation message split into the TOML field it names (`swarm[0].id`; "" for the
    document itself) and the problem, `explain`ed."""
    text = explain(message)
    what, where = text.rsplit(" - at `$", 1) if " - at `$" in text else (text, "")
    return where.rstrip("`").lstrip("."), what


_UNKNOWN = re.compile(r"Object contains unknown field `([^`]+)`(?: - at `\$([^`]*)`)?")
_ENUM = re.compile(r"Invalid enum value (\S+)(?: - at `\$([^`]*)`)?")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """ "; did you mean `x`?" for the choice closest to `word` (difflib), or ""."""
    close = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=0.6)
    return f"; did you mean `{close[0]}`?" if close else ""


def _type_at(info: Any, path: str) -> Any:
    """The `msgspec.inspect` type at a validation path (`.swarm[0].uav`) of type `info`, or None."""
    for part in re.findall(r"\.([^.\[]+)|\[\d+\]", path):
        while isinstance(info, mi.UnionType):  # an optional value: the one that is not None
            info = next((t for t in info.types if not isinstance(t, mi.NoneType)), None)
        if part:
            if not isinstance(info, mi.StructType):
                return None
            info = next((f.type for f in info.fields if f.encode_name == part), None)
        elif isinstance(info, (mi.ListType, mi.VarTupleType, mi.SetType, mi.FrozenSetType)):
            info = info.item_type
        elif isinstance(info, mi.DictType):
            info = info.value_type
        else:
            return None
    while isinstance(info, mi.UnionType):
        info = next((t for t in info.types if not isinstance(t, mi.NoneType)), None)
    return info


def hint(message: str, root: type, extra_keys: Iterable[str] = ()) -> str:
    """What to add to msgspec's validation `message` of a value of type `root`: "did you mean" for
    an unknown key (the closest key of its table, or of `extra_keys` at the top), the allowed values
    for an invalid enum value; "" otherwise."""
    unknown = _UNKNOWN.search(message)
    if unknown is not None:
        info = _type_at(mi.type_info(root), unknown.group(2) or "")
        if not isinstance(info, mi.StructType):
            return ""
        keys = [f.encode_name for f in info.fields]
        return did_you_mean(unknown.group(1), [*keys, *(extra_keys if not unknown.group(2) else ())])
    enum = _ENUM.search(message)
    if enum is not None:
        info = _type_at(mi.type_info(root), enum.group(2) or "")
        if isinstance(info, mi.LiteralType):
            return f"; expected one of {', '.join(repr(v) for v in info.values)}"
    return ""
