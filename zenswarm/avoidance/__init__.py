"""Inter-swarm avoidance rules: the one seam through which a rule plugs into the flight model.

A rule decides, for the focal UAVs of one decision, how to avoid UAVs of *other* swarms. It gets an
`Encounter` (the fleet's states and the candidate pairs, component-major as in `zenswarm.vectors`)
and returns an `Avoidance`: the pairs it counts as threats (its latches), and a force that joins the
repulsion (the paper's CPA push), or a direction that replaces the target direction (`vo`), or both.
Everything else (flocking terms, combination, flight constraints) stays the model's.

A rule is chosen in one place, the `avoidance` table of the parameters, by name: ``"paper"``,
``"vo"`` or a plug-in ``"package.module:name"`` (any object that satisfies `AvoidanceRule`)::

    [params]
    avoidance = "paper"              # a rule with its default parameters, or
    [params.avoidance]
    rule = "examples.keep_right:RULE"
    margin = 4.0                     # the rule's own, declared parameters

The same object runs in the engine, the batched engine, every UAV process and `optimize`, so a
rule whose pair terms are elementwise and whose per-focal sums run in pair order (`zenswarm.vectors`)
keeps every runtime bit-equal; `zenswarm.conformance.check_rule` proves it for a given rule.
docs/rules.md is the guide.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, runtime_checkable

import msgspec
import numpy as np

from zenswarm.bounds import Bound, NonNegative, Positive, did_you_mean, explain, hint
from zenswarm.vectors import F64, I64, Bool, dot

if TYPE_CHECKING:
    from zenswarm.params import Params

BUILTIN: dict[str, str] = {
    "paper": "zenswarm.avoidance.paper:RULE",
    "vo": "zenswarm.avoidance.vo:RULE",
}
"""The shipped rules by short name, and where they live."""

DEFAULT_RULE = "vo"


class RuleError(ValueError):
    """A rule named in the parameters cannot be found or does not satisfy `AvoidanceRule`."""


class AvoidanceParams(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base of every rule's parameter struct; `rule` names the rule as the parameters gave it.

    A rule subclasses it with its own fields (defaults, `msgspec.Meta` bounds, a docstring each)
    and may validate them in `__post_init__`.
    """

    rule: str

    docs: ClassVar[Mapping[str, tuple[str, str]]] = MappingProxyType({})
    """Unit ("-": none) and meaning of each parameter but `rule` (`zenswarm params` lists them)."""

    @property
    def reach(self) -> float:
        """The farthest pair [m] whose distance the rule reads, where it reads pairs beyond the
        model's ranges (D_safe2 for other swarms, D_safe1 for mates): the engines find candidate
        pairs within the largest of these (`zenswarm.engine.interaction_range`). 0: none."""
        return 0.0


@dataclass(frozen=True, slots=True)
class Encounter:
    """What a rule sees at one decision: the fleet (N rows), the focal UAVs (M) and the pairs (P).

    Vectors are component-major (3, ·), m and m/s. `pair_i`/`pair_j` index the fleet, sorted by
    (i, j); `diff` holds the pair rows (v_j − v_i, p_j − p_i); `other` lists, sorted, the pairs of
    different swarms within `D_safe2`, the only pairs a rule needs to look at.
    """

    pos: F64  # (3, N) m
    vel: F64  # (3, N) m/s
    swarm: I64  # (N,) swarm codes, ordered as the labels
    fixed_wing: Bool  # (N,)
    focal: I64  # (M,)
    goal_dir: F64  # (3, M) unit direction to each focal UAV's end point
    pair_i: I64  # (P,)
    pair_j: I64  # (P,)
    diff: F64  # (6, P)
    vv: F64  # (P,) |v_j − v_i|² [m²/s²]
    r: F64  # (P,) |p_j − p_i| [m]
    other: I64  # (Q,)
    latched: Bool  # (P,) the rule's latches from the previous decision
    gains: Mapping[str, F64] | None
    """Per fleet row, the values of the rule's `row_gains` (a batch of parameter sets), or None."""
    age: F64 | None = None
    """(N,) [s] how old each fleet row's state is (`zenswarm.model.Fleet.age`): 0 for the focal
    UAVs' own rows; None means 0 everywhere (perfect links)."""
    to_goal: F64 | None = None
    """(3, M) [m] from each focal UAV to its end point (`goal_dir` is its unit), or None."""

    @property
    def n(self) -> int:
        """Fleet size N."""
        return int(self.vel.shape[1])


@dataclass(frozen=True, slots=True)
class Avoidance:
    """A rule's decision for the focal UAVs."""

    latched: Bool  # (P,) the threat set O_i: pairs latched after this decision
    threats: I64  # (M,) |O_i| per focal UAV; > 0 means "in conflict" (exclusive combination)
    force: F64 | None = None
    """(3, M) force joining the repulsion (weighted by w1) [m/s], or None."""
    direction: F64 | None = None
    """(3, M) unit vectors replacing the target direction (weighted by w4), or None."""
    net: I64 | None = None
    """Pairs the ordinary repulsion acts on too (the safety net, applied if `inter_sep_net`)."""


@runtime_checkable
class AvoidanceRule(Protocol):
    """The interface of an avoidance rule."""

    name: str
    """Short name for tables and plots."""
    params: type[AvoidanceParams]
    """Its parameter struct (a subclass of `AvoidanceParams` with defaults)."""
    row_gains: tuple[str, ...]
    """Parameters that may differ per fleet row in a batch (read from `Encounter.gains`)."""
    conflict_keeps: Literal["velocity", "target"]
    """What `combine = "exclusive"` keeps beside the repulsion while a UAV has threats: its own
    velocity (the paper's Algorithm 1) or the target term (a direction-choosing rule)."""
    bounds: Mapping[str, Bound]
    """Search bounds of the parameters `optimize` may tune."""
    hysteresis: tuple[tuple[str, str], ...]
    """(on, off) parameter pairs with off ≥ on; the optimiser raises off to on when it samples less."""

    def gains(self, q: Any, p: Params) -> dict[str, float]:
        """The effective value of each of `row_gains` for parameters `q` (this rule's) and `p`."""
        ...

    def decide(self, enc: Encounter, q: Any, p: Params) -> Avoidance:
        """The rule's decision for `enc` with its parameters `q` and the model's `p`."""
        ...


@lru_cache(maxsize=64)
def resolve(spec: str) -> AvoidanceRule:
    """The rule named `spec`: a shipped name (`BUILTIN`) or ``"package.module:name"``.

    A plug-in module is imported like any other; the current directory is searched last, so a
    rule beside the scenario files works without installing it. Raises `RuleError`.
    """
    target = BUILTIN.get(spec, spec)
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        known = ", ".join(f'"{n}"' for n in BUILTIN)
        raise RuleError(
            f'unknown avoidance rule "{spec}": use {known} or "package.module:name"'
            + did_you_mean(spec, BUILTIN).replace("`", '"')
        )
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except (ImportError, TypeError, ValueError) as exc:  # TypeError: a relative name (".x")
        raise RuleError(f'avoidance rule "{spec}": cannot import {module_name} ({exc})') from None
    rule = getattr(module, attr, None)
    if rule is None:
        raise RuleError(f'avoidance rule "{spec}": {module_name} has no attribute {attr}')
    if not isinstance(rule, AvoidanceRule):
        raise RuleError(f'avoidance rule "{spec}" does not provide {", ".join(_missing(rule))}')
    if not (isinstance(rule.params, type) and issubclass(rule.params, AvoidanceParams)):
        raise RuleError(f'avoidance rule "{spec}": `params` must subclass zenswarm.avoidance.AvoidanceParams')
    return rule


def _missing(rule: object) -> list[str]:
    members = ("name", "params", "row_gains", "conflict_keeps", "bounds", "hysteresis", "gains", "decide")
    return [m for m in members if not hasattr(rule, m)]


def rule_params(value: object) -> AvoidanceParams:
    """The validated parameters of the rule that `value` selects.

    `value` is a rule name, a table ``{"rule": name, **its parameters}`` (the rule defaults to
    `DEFAULT_RULE`) or already a rule's `AvoidanceParams`. Raises `RuleError` or ValueError naming
    the offending key as ``avoidance.key``.
    """
    if isinstance(value, AvoidanceParams):
        rule = resolve(value.rule)
        if type(value) is not rule.params:
            raise RuleError(f'avoidance: parameters of type {type(value).__name__} for rule "{value.rule}"')
        return value
    if isinstance(value, str):
        table: dict[str, Any] = {"rule": value}
    elif isinstance(value, Mapping):
        table = {"rule": DEFAULT_RULE, **value}
    else:
        raise ValueError(f"avoidance: expected a rule name or a table, got {type(value).__name__}")
    if not isinstance(table["rule"], str):
        raise ValueError("avoidance.rule: expected a rule name (str)")
    rule = resolve(table["rule"])
    try:
        return msgspec.convert(table, rule.params, strict=False)
    except msgspec.ValidationError as exc:
        text = explain(str(exc))
        more = hint(str(exc), rule.params)
        if " - at `$." in text:
            what, where = text.rsplit(" - at `$.", 1)
            raise ValueError(f"avoidance.{where.rstrip('`')}: {what}{more}") from None
        raise ValueError(f"avoidance ({rule.name}): {text.removesuffix(' - at `$`')}{more}") from None


def params_table(q: AvoidanceParams) -> dict[str, Any]:
    """`q` as a TOML/JSON table (None values, which TOML cannot hold, are left out)."""
    return {k: v for k, v in msgspec.structs.asdict(q).items() if v is not None}


@dataclass(frozen=True, slots=True)
class Approach:
    """The straight-line closest approach of the other-swarm pairs `Encounter.other` (Q of them)."""

    rel: F64  # (3, Q) p_j − p_i [m]
    v_rel: F64  # (3, Q) v_j − v_i [m/s]
    moving: Bool  # (Q,) |v_ij|² ≥ 1e-12: the pair has a closest approach
    tau: F64  # (Q,) time to it, −p·v/|v|² [s]; inf where not moving
    miss: F64  # (3, Q) the miss vector p + v·τ [m] (p where not moving)


def closest_approach(enc: Encounter) -> Approach:
    """`Approach` of `enc.other`, elementwise (bit-exact in every runtime)."""
    other = enc.other
    d = enc.diff.take(other, axis=1)
    v_rel, rel = d[:3], d[3:]
    vv = enc.vv[other]
    moving = vv >= 1e-12
    tau = np.where(moving, -dot(rel, v_rel) / np.where(moving, vv, 1.0), np.inf)
    miss = rel + v_rel * np.where(moving, tau, 0.0)
    return Approach(rel=rel, v_rel=v_rel, moving=moving, tau=tau, miss=miss)


def no_threats(enc: Encounter) -> tuple[Bool, I64]:
    """Empty latches (P,) and zero threat counts (M,): the answer when no other-swarm pair is in range."""
    return np.zeros(len(enc.latched), dtype=np.bool_), np.zeros(len(enc.focal), dtype=np.int64)


__all__ = [
    "BUILTIN",
    "Approach",
    "Avoidance",
    "AvoidanceParams",
    "AvoidanceRule",
    "Bound",
    "Encounter",
    "NonNegative",
    "Positive",
    "RuleError",
    "closest_approach",
    "no_threats",
    "params_table",
    "resolve",
    "rule_params",
]
