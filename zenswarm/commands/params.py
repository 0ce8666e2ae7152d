"""List every parameter key: unit, default, the values a file may give it, the range `optimize`
searches, and its meaning.

The keys of the flight model (docs/spec/model.md §7: a scenario's `[params]` table, a `--params`
file; `dt`, `t_max` and `d0` a scenario sets at its top level), of each shipped avoidance rule
(the `avoidance` table) and of the link conditions (a scenario's `[comm]` table, flags of
`simulate` and `launch`). Generated from the parameter structs, so it is what the validation takes.
Give KEYS to list only those.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

HELP = "list every parameter key with its unit, default, bounds and meaning"


@dataclass(frozen=True, slots=True)
class Row:
    table: str
    key: str
    unit: str
    default: str
    valid: str
    search: str
    meaning: str


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keys", nargs="*", metavar="KEY", help="list only these keys (default: every key)")
    parser.add_argument("--json", action="store_true", help="one JSON object per key instead of tables")


def _number(value: float) -> str:
    return f"{value:g}"


def valid_values(info: Any) -> str:
    """What a file may give a field of msgspec type `info` (`msgspec.inspect`), in words."""
    import msgspec.inspect as mi

    if isinstance(info, mi.UnionType):
        parts = [valid_values(t) for t in info.types if not isinstance(t, mi.NoneType)]
        return " | ".join(parts) + (" | unset" if any(isinstance(t, mi.NoneType) for t in info.types) else "")
    if isinstance(info, mi.LiteralType):
        return " | ".join(str(v) for v in info.values)
    if isinstance(info, mi.BoolType):
        return "true | false"
    if isinstance(info, (mi.FloatType, mi.IntType)):
        kind = "integer" if isinstance(info, mi.IntType) else "number"
        lo = (
            "(" + _number(info.gt)
            if info.gt is not None
            else "[" + _number(info.ge)
            if info.ge is not None
            else ""
        )
        hi = (
            _number(info.lt) + ")"
            if info.lt is not None
            else _number(info.le) + "]"
            if info.le is not None
            else ""
        )
        return f"{kind} in {lo or '(-inf'}, {hi or 'inf)'}"
    if isinstance(info, mi.StrType):
        return "text"
    if isinstance(info, mi.AnyType):
        return "a rule name or table"
    return type(info).__name__.removesuffix("Type").lower()


def _default(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return _number(value)
    if hasattr(value, "rule"):
        return str(value.rule)
    return str(value)


def struct_rows(
    table: str, cls: type, docs: Mapping[str, tuple[str, str]], search: Mapping[str, Any]
) -> list[Row]:
    """One row per field of the msgspec struct `cls` (but a rule's `rule`)."""
    import msgspec
    import msgspec.inspect as mi

    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType)
    rows = []
    for field in info.fields:
        if field.name == "rule":
            continue
        unit, meaning = docs.get(field.name, ("?", "?"))
        bound = search.get(field.name)
        scale = "" if bound is None or bound.scale == "linear" else f" ({bound.scale})"
        rows.append(
            Row(
                table=table,
                key=field.name,
                unit=unit,
                default=_default(field.default if field.default is not msgspec.NODEFAULT else None),
                valid=valid_values(field.type),
                search="" if bound is None else f"{_number(bound.lo)}..{_number(bound.hi)}{scale}",
                meaning=meaning,
            )
        )
    return rows


def every_row() -> list[Row]:
    """Every key of the model, of each shipped avoidance rule and of the link conditions."""
    from zenswarm.avoidance import BUILTIN, DEFAULT_RULE, resolve
    from zenswarm.comm import CommParams
    from zenswarm.optimize.space import BOUNDS
    from zenswarm.params import PARAM_DOCS, Params

    rows = struct_rows("model", Params, PARAM_DOCS, BOUNDS)
    for name in sorted(BUILTIN, key=lambda n: n != DEFAULT_RULE):
        rule = resolve(name)
        rows += struct_rows(f"avoidance {name}", rule.params, rule.params.docs, rule.bounds)
    return rows + struct_rows("comm", CommParams, CommParams.docs, {})


TITLES = {
    "model": "model (a scenario's [params] or a --params file; dt, t_max, d0 at a scenario's top level)",
    "comm": "link conditions (a scenario's [comm]; flags of simulate and launch)",
}


def table_text(rows: list[Row]) -> str:
    """The rows as aligned tables, one per parameter table."""
    heads = ("key", "unit", "default", "valid", "optimize searches", "meaning")
    out: list[str] = []
    for table in dict.fromkeys(r.table for r in rows):
        mine = [(r.key, r.unit, r.default, r.valid, r.search, r.meaning) for r in rows if r.table == table]
        where = "[params.avoidance] in a scenario, [avoidance] in a --params file"
        title = TITLES.get(table) or f"avoidance rule {table.split()[1]!r} ({where})"
        widths = [max(len(c[i]) for c in [heads, *mine]) for i in range(5)]
        out += ["", title]
        for cells in [heads, *mine]:
            out.append(
                "  " + "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=False)) + "  " + cells[5]
            )
    return "\n".join(out[1:])


def run(args: argparse.Namespace) -> int:
    import difflib

    from zenswarm.commands.common import bad_input

    rows = every_row()
    if args.keys:
        known = sorted({r.key for r in rows})
        for key in args.keys:
            if key not in known:
                close = difflib.get_close_matches(key, known, n=1)
                hint = f"; did you mean `{close[0]}`?" if close else ""
                return bad_input(f"no parameter key `{key}`{hint} (zenswarm params lists them)")
        rows = [r for r in rows if r.key in args.keys]
    if args.json:
        for r in rows:
            print(json.dumps(asdict(r), ensure_ascii=False))
    else:
        print(table_text(rows))
    return 0
