"""The vocabulary for declaring parameters: constrained numbers and the search bounds of `optimize`.

`Params` and every avoidance rule's parameter struct declare their fields with these, so a rule
needs nothing from `zenswarm.params` at run time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0)]
Scale = Literal["log", "linear"]


@dataclass(frozen=True, slots=True)
class Bound:
    """Search range of one parameter `optimize` may tune, in natural units; `unit` is for tables."""

    name: str
    lo: float
    hi: float
    scale: Scale
    unit: str
    why: str
