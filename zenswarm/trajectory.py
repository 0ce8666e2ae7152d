"""A recorded run: what both runtimes produce and what analysis consumes.

Arrays are in canonical UAV order; SI units; rows are NaN once a UAV's swarm has arrived and left
(the sample of the arrival step itself is kept).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from zenswarm.model import F64
from zenswarm.params import Params


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A recorded run. Rows of `position`/`velocity` are NaN once a UAV's swarm has arrived."""

    scenario: str
    engine: str
    params: Params
    t: F64  # (T,) s
    ids: list[str]  # (N,) canonical order
    swarm: list[str]  # (N,) swarm label per UAV
    uav_type: list[str]  # (N,)
    target: F64  # (N, 3) m
    position: F64  # (T, N, 3) m
    velocity: F64  # (T, N, 3) m/s
    arrival_time: dict[str, float | None] = field(default_factory=dict)  # per swarm label, s

    @property
    def steps(self) -> int:
        return len(self.t) - 1
