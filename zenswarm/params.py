"""Model parameters: every key of model.md §7, with the spec's defaults.

Units are SI (m, s, m/s, rad); `theta_max` is per step of `dt`. The same names are used in TOML
(`[params]` tables and `--params FILE.toml`), in code and in the CMA-ES vector order. Run-level
values that a scenario sets at its top level (`dt`, `t_max`, `safe_distance` = `d0`) live here too,
so that one frozen struct is everything the model needs.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0)]

AlignmentMode = Literal["friction", "plain"]
TargetMode = Literal["unit", "raw"]
Combine = Literal["additive", "exclusive"]
CpaDirection = Literal["spec", "h_only"]
CpaMagnitude = Literal["psi", "eq32_literal"]
Avoidance = Literal["paper", "vo"]


class Params(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """All tunables of the flight model (model.md §7). Immutable; use `with_overrides` to vary."""

    # run
    dt: Positive = 0.1
    """Time step [s]."""
    t_max: Positive = 250.0
    """Hard cap on the run length [s]; reaching it counts as a failure."""
    d0: Positive = 15.0
    """Safe separation distance between UAVs of different swarms [m]."""
    goal_radius: Positive = 30.0
    """A swarm has arrived when its centroid is this close to its end point [m]."""
    # flight envelope
    v0: Positive = 5.0
    """Cruise speed of fixed-wing UAVs and speed cap v_max of quadrotors [m/s]."""
    theta_max: Positive = 0.05
    """Maximum turn between two consecutive velocities [rad/step]."""
    a_max: Positive = 2.5
    """Quadrotor acceleration cap [m/s²]."""
    pitch_max: Annotated[float, msgspec.Meta(gt=0, lt=math.pi / 2)] = 0.74
    """Upper flight-path-angle bound A [rad]."""
    pitch_min: Annotated[float, msgspec.Meta(lt=0, gt=-math.pi / 2)] = -0.74
    """Lower flight-path-angle bound B [rad]."""
    tau_c: NonNegative = 0.0
    """Velocity-command lag [s]; 0 applies eq 13 literally, 1.0 is the recommended smoothing."""
    # weights (eq 15)
    w1: NonNegative = 427.0
    w2: NonNegative = 0.225
    w3: NonNegative = 0.452
    w4: NonNegative = 548.0
    # repulsion (eq 5-6)
    k: NonNegative = 20.0
    """Repulsion gain [m^½·m/s]."""
    d_sep: Positive = 25.0
    """Intra-swarm repulsion range [m]."""
    r_min: Positive = 0.1
    """Distance floor of the 1/√r law [m]."""
    D_safe1: Positive = 80.0
    """Flocking-neighbour range [m]."""
    # alignment (eq 7-10)
    alignment_mode: AlignmentMode = "friction"
    C_tor: NonNegative = 0.05
    v_tor: NonNegative = 0.6
    k_tor: Positive = 3.2
    a_tor: Positive = 4.0
    r0_tor: float = 30.0
    # target (eq 12)
    target_mode: TargetMode = "unit"
    # inter-swarm CPA rule (eq 25-33, Algorithm 1)
    D_safe2: Positive = 150.0
    """Inter-swarm interaction range [m]."""
    tau_h: Positive = 30.0
    """CPA look-ahead horizon [s]."""
    m_on: NonNegative = 0.5
    """Margin over d0 that switches the CPA force on [m]."""
    m_off: NonNegative = 3.0
    """Margin over d0 that keeps a latched CPA force on [m] (hysteresis)."""
    sin_min: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.5
    """sin of the angle below which an encounter is head-on/overtaking rather than crossing."""
    overtake_miss_min: NonNegative = 0.5
    """Perpendicular miss distance below which overtaking uses the label tie-break [m]."""
    k_cpa: NonNegative | None = None
    """CPA force gain; None means equal to `k` (the paper: 'the same magnitude')."""
    combine: Combine = "additive"
    inter_sep_net: bool = True
    """Other-swarm UAVs closer than d0 without a CPA threat enter the ordinary repulsion."""
    cpa_direction: CpaDirection = "spec"
    """Diagnostic ablation: 'h_only' is the paper-literal eq 32 direction without fallbacks."""
    cpa_magnitude: CpaMagnitude = "psi"
    """Diagnostic ablation: 'eq32_literal' multiplies by sin α · d_line / |p| (collides)."""
    # inter-swarm avoidance rule (zenswarm.avoidance; docs/avoidance-study/results.md)
    avoidance: Avoidance = "vo"
    """'vo' (default): turn-aware joint velocity selection (zenswarm.avoidance), safe in dense
    encounters; 'paper': the paper's CPA push exactly as model.md §3 specifies it."""
    vo_b_on: NonNegative = 5.0
    """'vo': buffer over d0 of the planned miss; a pair latches below d0 + vo_b_on [m]."""
    vo_b_off: NonNegative = 8.0
    """'vo': buffer over d0 that keeps a latched pair latched (hysteresis) [m]."""
    vo_yaw_step: Annotated[float, msgspec.Meta(gt=0, le=math.pi)] = math.radians(15.0)
    """'vo': yaw spacing Δψ of the candidate grid [rad]."""
    vo_yaw_count: Annotated[int, msgspec.Meta(ge=0, le=24)] = 8
    """'vo': candidate yaw offsets per side, δ ∈ {0, ±Δψ, …, ±count·Δψ}."""
    vo_pitch_step: Annotated[float, msgspec.Meta(gt=0, lt=math.pi / 2)] = 0.25
    """'vo': flight-path-angle spacing Δγ of the grid [rad] (clipped to the pitch limits)."""
    vo_pitch_count: Annotated[int, msgspec.Meta(ge=0, le=6)] = 2
    """'vo': candidate flight-path angles per side, γ ∈ {0, ±Δγ, …, ±count·Δγ}."""
    vo_w_dev: NonNegative = 2.0
    """'vo': cost weight of 1 − cos(angle to the target direction)."""
    vo_w_smooth: NonNegative = 0.6
    """'vo': cost weight of 1 − cos(turn from the current velocity)."""
    vo_w_port: NonNegative = 0.2
    """'vo': cost per rad of yaw offset to port (right-of-way: prefer starboard) [1/rad]."""
    vo_w_pitch: NonNegative = 0.5
    """'vo': cost per rad² of flight-path angle [1/rad²]."""
    vo_w_unsafe: NonNegative = 1000.0
    """'vo': cost of a candidate whose joint miss is below d0 + vo_b_on."""
    vo_k_unsafe: NonNegative = 100.0
    """'vo': extra cost per metre of that shortfall [1/m]."""
    # fitness (eq 16-24)
    d_col: Positive = 15.0
    a_up: Positive = 1e-4
    v_flock: Positive = 5.0
    v_up: Positive = 1.5

    def __post_init__(self) -> None:
        if self.m_off < self.m_on:
            raise ValueError(f"m_off ({self.m_off}) must be >= m_on ({self.m_on}) for the hysteresis")
        if self.vo_b_off < self.vo_b_on:
            raise ValueError(
                f"vo_b_off ({self.vo_b_off}) must be >= vo_b_on ({self.vo_b_on}) for the hysteresis"
            )

    @property
    def k_cpa_effective(self) -> float:
        """The CPA gain actually used: `k_cpa`, or `k` when unset."""
        return self.k if self.k_cpa is None else self.k_cpa

    def with_overrides(self, overrides: dict[str, Any], *, source: str = "overrides") -> Params:
        """A copy with `overrides` applied and validated; errors name `source` and the key."""
        merged = {**msgspec.structs.asdict(self), **overrides}
        return params_from_dict(merged, source=source)


PAPER_METHOD: dict[str, Any] = {"avoidance": "paper"}
"""Overrides that select the paper's method (with the published weights, the §7 defaults)."""

PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in msgspec.structs.fields(Params))


class ParamsError(ValueError):
    """A parameter file or table is malformed; the message names the file and the key."""


def params_from_dict(table: dict[str, Any], *, source: str) -> Params:
    """Validate a §7 key/value table into `Params`; raises `ParamsError` naming `source`."""
    try:
        return msgspec.convert(table, Params, strict=False)
    except (msgspec.ValidationError, ValueError) as exc:
        raise ParamsError(f"{source}: {_describe(exc)}") from None


@dataclass(frozen=True, slots=True)
class ParamOverrides:
    """A validated table of §7 keys from a `--params` file, applied over a scenario's own values."""

    table: dict[str, Any]
    source: str


def load_params(path: str | Path) -> ParamOverrides:
    """Read a `--params FILE.toml`: a flat table of §7 keys, or one `[params]` table."""
    path = Path(path)
    try:
        table = msgspec.toml.decode(path.read_bytes())
    except FileNotFoundError:
        raise ParamsError(f"{path}: no such file") from None
    except msgspec.DecodeError as exc:
        raise ParamsError(f"{path}: not valid TOML ({exc})") from None
    if set(table) == {"params"} and isinstance(table["params"], dict):
        table = table["params"]
    Params().with_overrides(table, source=str(path))  # validate now, so the error names the file
    return ParamOverrides(table=table, source=str(path))


def _describe(exc: Exception) -> str:
    """msgspec's message with its JSON path (`$.k`) spelled as a TOML key (`k`)."""
    return re.sub(
        r" - at `\$\.?([^`]*)`", lambda m: f" (at key `{m.group(1)}`)" if m.group(1) else "", str(exc)
    )
