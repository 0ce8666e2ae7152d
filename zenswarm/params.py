"""Model parameters: every key of docs/spec/model.md §7, with the spec's defaults.

Units are SI (m, s, m/s, rad); `theta_max` is per step of `dt`. The same names are used in TOML
(`[params]` tables and `--params FILE.toml`), in code and in the CMA-ES vector order. Run-level
values that a scenario sets at its top level (`dt`, `t_max`, `d0`) live here too,
so that one frozen struct is everything the model needs.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from zenswarm.avoidance import BUILTIN, DEFAULT_RULE, AvoidanceRule, resolve, rule_params
from zenswarm.avoidance import params_table as avoidance_table
from zenswarm.bounds import (
    MAX_STEPS,
    Angle,
    Distance,
    Duration,
    Finite,
    NonNegative,
    NonNegativeDuration,
    Positive,
    Speed,
    TimeStep,
    explain,
    hint,
)
from zenswarm.files import read_input

AlignmentMode = Literal["friction", "plain"]
TargetMode = Literal["unit", "raw"]
Combine = Literal["additive", "exclusive"]

T_MAX_TOLERANCE_S = 1e-9
"""A step k reaches t_max when k·dt ≥ t_max − this (so 2500 · 0.1 s = 250.00000000000003 s ends a
run of 250 s, and so would 249.99999999999997 s)."""


def steps_of(t_max: float, dt: float) -> int:
    """The number of steps of a run of `t_max` in steps of `dt` when it does not end early (every
    swarm arrived): its last step is the first k with k·dt ≥ t_max (to within `T_MAX_TOLERANCE_S`).

    So a run of 0.25 s in steps of 0.1 s takes 3 steps (its last sample is at 0.3 s). This is the
    one definition that the engines, the clock, the in-memory agents and the progress bars share.
    """
    k = max(0, math.ceil(t_max / dt))  # a first guess, exact up to the rounding of k·dt
    while k > 0 and (k - 1) * dt >= t_max - T_MAX_TOLERANCE_S:
        k -= 1
    while k * dt < t_max - T_MAX_TOLERANCE_S:
        k += 1
    return k


class Params(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """All tunables of the flight model (docs/spec/model.md §7). Immutable; use `with_overrides` to vary."""

    # run
    dt: TimeStep = 0.1
    """Time step [s]."""
    t_max: Duration = 250.0
    """Hard cap on the run length [s]; reaching it counts as a failure. A run that reaches it ends
    after `max_steps` steps: the first k with k·dt ≥ t_max."""
    d0: Distance = 15.0
    """Safe separation distance between UAVs of different swarms [m]."""
    goal_radius: Distance = 30.0
    """A swarm has arrived when its centroid is this close to its end point [m]."""
    # flight envelope
    v0: Speed = 5.0
    """Cruise speed of fixed-wing UAVs and speed cap v_max of quadrotors [m/s]."""
    theta_max: Angle = 0.05
    """Maximum turn between two consecutive velocities [rad/step]."""
    a_max: Positive = 2.5
    """Quadrotor acceleration cap [m/s²]."""
    pitch_max: Annotated[float, msgspec.Meta(gt=0, lt=math.pi / 2)] = 0.74
    """Upper flight-path-angle bound A [rad]."""
    pitch_min: Annotated[float, msgspec.Meta(lt=0, gt=-math.pi / 2)] = -0.74
    """Lower flight-path-angle bound B [rad]."""
    tau_c: NonNegativeDuration = 0.0
    """Velocity-command lag [s]; 0 applies eq 13 literally, 1.0 is the recommended smoothing."""
    # weights (eq 15)
    w1: NonNegative = 427.0
    w2: NonNegative = 0.225
    w3: NonNegative = 0.452
    w4: NonNegative = 548.0
    # repulsion (eq 5-6)
    k: NonNegative = 20.0
    """Repulsion gain [m^½·m/s]."""
    d_sep: Distance = 25.0
    """Intra-swarm repulsion range [m]."""
    r_min: Distance = 0.1
    """Distance floor of the 1/√r law [m]."""
    D_safe1: Distance = 80.0
    """Flocking-neighbour range [m]."""
    # alignment (eq 7-10)
    alignment_mode: AlignmentMode = "friction"
    C_tor: NonNegative = 0.05
    v_tor: NonNegative = 0.6
    k_tor: Positive = 3.2
    a_tor: Positive = 4.0
    r0_tor: Finite = 30.0
    # target (eq 12)
    target_mode: TargetMode = "unit"
    # inter-swarm interaction, shared by every avoidance rule
    D_safe2: Distance = 150.0
    """Inter-swarm interaction range: other-swarm UAVs closer than this reach the avoidance rule [m]."""
    tau_h: Duration = 30.0
    """Look-ahead horizon of the avoidance rules [s]."""
    combine: Combine = "additive"
    """'exclusive': while a UAV has threats, only repulsion and what its rule keeps (Algorithm 1)."""
    inter_sep_net: bool = True
    """Other-swarm UAVs closer than d0 that the rule names enter the ordinary repulsion (safety net)."""
    avoidance: Any = DEFAULT_RULE
    """The inter-swarm avoidance rule and its parameters (`zenswarm.avoidance`): given as a rule
    name ("vo", the default; "paper"; or "package.module:name") or a table `{rule = …, …}`, held
    as that rule's validated `AvoidanceParams`."""
    # fitness (eq 16-24)
    d_col: Distance = 15.0
    a_up: Positive = 1e-4
    v_flock: Speed = 5.0
    v_up: Speed = 1.5

    def __post_init__(self) -> None:
        if self.t_max / self.dt > MAX_STEPS:
            raise ValueError(
                f"t_max / dt = {self.t_max:g} / {self.dt:g} is more than {MAX_STEPS:.0e} steps"
                " (zenswarm.bounds.MAX_STEPS)"
            )
        msgspec.structs.force_setattr(self, "avoidance", rule_params(self.avoidance))

    @property
    def max_steps(self) -> int:
        """The number of steps of a run that reaches `t_max` (`steps_of(t_max, dt)`)."""
        return steps_of(self.t_max, self.dt)

    @property
    def rule(self) -> AvoidanceRule:
        """The avoidance rule these parameters select."""
        return resolve(self.avoidance.rule)

    def with_overrides(self, overrides: dict[str, Any], *, source: str = "overrides") -> Params:
        """A copy with `overrides` applied and validated; errors name `source` and the key.

        An `avoidance` table without `rule` (or naming the same rule) updates the current rule's
        parameters; naming another rule starts from that rule's defaults.
        """
        return params_from_dict(merge_tables(params_table(self), overrides), source=source)


PARAM_DOCS: dict[str, tuple[str, str]] = {
    "dt": ("s", "time step"),
    "t_max": ("s", "hard cap on the run length; reaching it counts as a failure"),
    "d0": ("m", "safe separation distance between UAVs of different swarms (formerly `safe_distance`)"),
    "goal_radius": ("m", "a swarm has arrived when its centroid is this close to its end point"),
    "v0": ("m/s", "cruise speed of fixed-wing UAVs, speed cap of quadrotors"),
    "theta_max": ("rad/step", "largest turn between two consecutive velocities"),
    "a_max": ("m/s²", "quadrotor acceleration cap"),
    "pitch_max": ("rad", "upper flight-path-angle bound A"),
    "pitch_min": ("rad", "lower flight-path-angle bound B"),
    "tau_c": ("s", "velocity-command lag; 0 applies eq 13 literally, 1.0 smooths"),
    "w1": ("-", "weight of separation and the CPA force (eq 15)"),
    "w2": ("-", "weight of alignment (eq 15)"),
    "w3": ("1/s", "weight of cohesion (eq 15)"),
    "w4": ("-", "weight of the target term (eq 15)"),
    "k": ("m^½·m/s", "repulsion gain (eq 5-6)"),
    "d_sep": ("m", "intra-swarm repulsion range"),
    "r_min": ("m", "distance floor of the 1/√r law"),
    "D_safe1": ("m", "flocking-neighbour range"),
    "alignment_mode": ("-", "alignment form: velocity friction (eq 7-10) or plain averaging"),
    "C_tor": ("-", "alignment friction coefficient C^tor"),
    "v_tor": ("m/s", "velocity-difference slack v^tor of the friction term"),
    "k_tor": ("1/s", "gain k^tor of the braking curve"),
    "a_tor": ("m/s²", "acceleration a^tor of the braking curve"),
    "r0_tor": ("m", "offset r_0^tor of the braking curve"),
    "target_mode": ("-", "target term: unit direction or raw offset (eq 12)"),
    "D_safe2": ("m", "inter-swarm range: other-swarm UAVs closer than this reach the avoidance rule"),
    "tau_h": ("s", "look-ahead horizon of the avoidance rules"),
    "combine": ("-", "exclusive: while a UAV has threats, only repulsion and what its rule keeps (Alg. 1)"),
    "inter_sep_net": ("bool", "other-swarm UAVs closer than d0 that the rule names enter the repulsion"),
    "avoidance": ("-", "the inter-swarm avoidance rule and its parameters (the tables below)"),
    "d_col": ("m", "fitness: danger-zone distance of ξ_col (eq 16)"),
    "a_up": ("-", "fitness: tolerance of the collision term F_col = F2(ξ_col, a_up) (eq 24)"),
    "v_flock": ("m/s", "fitness: designated flocking speed (eq 19, 24)"),
    "v_up": ("m/s", "fitness: speed tolerance of F_speed (eq 24)"),
}
"""Unit ("-": none) and meaning of every key of `Params` (`zenswarm params` lists them)."""

PAPER_METHOD: dict[str, Any] = {"avoidance": "paper"}
"""Overrides that select the paper's method (with the published weights, the §7 defaults)."""


def params_table(p: Params) -> dict[str, Any]:
    """Every parameter of `p` as a table of §7 keys, the rule's as the `avoidance` sub-table;
    `params_from_dict` of it gives `p` back (`None` values, which TOML cannot hold, are left out)."""
    table = {k: v for k, v in msgspec.structs.asdict(p).items() if v is not None}
    table["avoidance"] = avoidance_table(p.avoidance)
    return table


RUN_KEYS: tuple[str, ...] = ("dt", "t_max", "d0")
"""Run-level values: a scenario sets them at its top level (`dt`, `t_max`, `d0`)."""


def params_toml(p: Params, comments: list[str] = []) -> str:  # noqa: B006 (never mutated)
    """A `--params` file that reproduces `p` on any scenario: every key but the scenario's own
    run-level values (`RUN_KEYS`), floats as their shortest repr."""
    head = "".join(f"# {line}\n" for line in comments)
    table = {k: v for k, v in params_table(p).items() if k not in RUN_KEYS}
    return head + msgspec.toml.encode(table).decode()


def merge_tables(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """`overrides` over `base`; an `avoidance` given as a table merges into the same rule's table."""
    merged = {**base, **overrides}
    tables = (str, dict)  # anything else is left for the validation to name
    if (
        "avoidance" in overrides
        and isinstance(overrides["avoidance"], tables)
        and isinstance(base.get("avoidance"), tables)
    ):
        new, old = overrides["avoidance"], base["avoidance"]
        old_t = {"rule": old} if isinstance(old, str) else dict(old)
        new_t = {"rule": new} if isinstance(new, str) else dict(new)
        same = new_t.get("rule", old_t.get("rule")) == old_t.get("rule")
        merged["avoidance"] = {**old_t, **new_t} if same and not isinstance(new, str) else new_t
    return merged


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in msgspec.structs.fields(Params))


class ParamsError(ValueError):
    """A parameter file or table is malformed; the message names the file and the key."""


def params_from_dict(table: dict[str, Any], *, source: str) -> Params:
    """Validate a §7 key/value table into `Params`; raises `ParamsError` naming `source`."""
    try:
        return msgspec.convert(table, Params, strict=False)
    except (msgspec.ValidationError, ValueError) as exc:
        more = _rule_hint(exc) or ("" if str(exc).startswith("avoidance") else hint(str(exc), Params))
        raise ParamsError(f"{source}: {_describe(exc)}{more}") from None


def _rule_hint(exc: Exception) -> str:
    """Where an unknown key belongs if it is a parameter of a shipped avoidance rule."""
    found = re.search(r"unknown field `([^`]+)`", str(exc))
    if found is None:
        return ""
    key = found.group(1)
    owners = [
        name for name in BUILTIN if key in {f.name for f in msgspec.structs.fields(resolve(name).params)}
    ]
    if not owners:
        return ""
    rules = " and ".join(map(repr, owners))
    return f"; `{key}` is a parameter of the avoidance rule {rules}: set it in the `avoidance` table"


@dataclass(frozen=True, slots=True)
class ParamOverrides:
    """A validated table of §7 keys from a `--params` file, applied over a scenario's own values."""

    table: dict[str, Any]
    source: str


def load_params(path: str | Path) -> ParamOverrides:
    """Read a `--params FILE.toml`: a flat table of §7 keys, or one `[params]` table."""
    path = Path(path)
    raw = read_input(path, ParamsError)
    try:
        table = msgspec.toml.decode(raw)
    except msgspec.DecodeError as exc:
        raise ParamsError(f"{path}: not valid TOML ({exc})") from None
    if set(table) == {"params"} and isinstance(table["params"], dict):
        table = table["params"]
    Params().with_overrides(table, source=str(path))  # validate now, so the error names the file
    return ParamOverrides(table=table, source=str(path))


def _describe(exc: Exception) -> str:
    """msgspec's message with its JSON path (`$.k`) spelled as a TOML key (`k`)."""
    return re.sub(
        r" - at `\$\.?([^`]*)`",
        lambda m: f" (at key `{m.group(1)}`)" if m.group(1) else "",
        explain(str(exc)),
    )
