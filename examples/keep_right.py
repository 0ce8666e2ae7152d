"""A worked example of an avoidance rule plug-in: keep right.

When a UAV of another swarm is on a near-collision course — the straight-line closest point of
approach is less than d0 + `margin` away, ahead within the look-ahead τ_h, the UAV within
D_safe2 — the focal UAV flies its target direction turned `turn` radians to starboard,
horizontally, until the pair clears d0 + `margin_off` (hysteresis). Both UAVs of a head-on pair
turn right, as on a road. Frame and units as in `zenswarm.model`: metres, seconds, z up.

Use it by name in a scenario's or a `--params` file's parameters (from the repository root, or
with this folder importable)::

    [params.avoidance]
    rule = "examples.keep_right:RULE"
    margin = 5.0
    turn = 0.6

and check it in every runtime with `zenswarm check-rule examples.keep_right:RULE`. docs/rules.md
walks through this file.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, Literal

import msgspec
import numpy as np

from zenswarm.avoidance import (
    Avoidance,
    AvoidanceParams,
    Bound,
    Encounter,
    NonNegative,
    closest_approach,
    no_threats,
)
from zenswarm.vectors import norm, starboard_of

if TYPE_CHECKING:
    from zenswarm.params import Params


class KeepRightParams(AvoidanceParams, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Parameters of the keep-right rule."""

    rule: str = "examples.keep_right:RULE"
    margin: NonNegative = 5.0
    """A pair is a threat while its straight-line miss is below d0 + margin [m]."""
    margin_off: NonNegative = 10.0
    """A threat stays latched until its miss exceeds d0 + margin_off [m]."""
    turn: Annotated[float, msgspec.Meta(ge=0, le=math.pi / 2)] = 0.6
    """Turn of the target direction to starboard while in conflict [rad]."""

    def __post_init__(self) -> None:
        if self.margin_off < self.margin:
            raise ValueError(f"margin_off ({self.margin_off}) must be >= margin ({self.margin})")


class KeepRight:
    """Turn right while a UAV of another swarm is on a near-collision course."""

    name = "keep_right"
    params = KeepRightParams
    row_gains: tuple[str, ...] = ()
    conflict_keeps: Literal["velocity", "target"] = "target"
    hysteresis = (("margin", "margin_off"),)
    bounds = MappingProxyType(
        {
            "margin": Bound("margin", 0.0, 20.0, "linear", "m", "threat margin over d0"),
            "turn": Bound("turn", 0.1, 1.5, "linear", "rad", "turn to starboard while in conflict"),
        }
    )

    def gains(self, q: KeepRightParams, p: Params) -> dict[str, float]:
        return {}

    def decide(self, enc: Encounter, q: KeepRightParams, p: Params) -> Avoidance:
        latched, threats = no_threats(enc)
        other = enc.other
        if not len(other):
            return Avoidance(latched=latched, threats=threats)
        # the straight-line closest approach of each other-swarm pair in range (bit-exact)
        cpa = closest_approach(enc)
        limit = p.d0 + np.where(enc.latched[other], q.margin_off, q.margin)
        ahead = cpa.moving & (cpa.tau > 0.0) & (cpa.tau <= p.tau_h)
        threat = other[ahead & (norm(cpa.miss) < limit)]
        latched[threat] = True
        # threats per focal UAV: counts are exact, so any order of the pairs gives the same answer
        slot = np.full(enc.n, -1, dtype=np.int64)
        slot[enc.focal] = np.arange(len(enc.focal), dtype=np.int64)
        threats = np.bincount(slot[enc.pair_i[threat]], minlength=len(enc.focal)).astype(np.int64)
        # the target direction turned to starboard: cos·ĝ + sin·starboard(ĝ) is a unit vector
        turned = math.cos(q.turn) * enc.goal_dir + math.sin(q.turn) * starboard_of(enc.goal_dir)
        direction = np.where(threats > 0, turned, enc.goal_dir)
        # the model's safety net: every other-swarm UAV inside d0 also repels
        net = other[enc.r[other] < p.d0]
        return Avoidance(latched=latched, threats=threats, direction=direction, net=net)


RULE = KeepRight()
