"""A recorded run: what both runtimes produce and what analysis consumes.

Arrays are in canonical UAV order; SI units; rows are NaN once a UAV's swarm has arrived and left
(the sample of the arrival step itself is kept).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zenswarm.model import F64
from zenswarm.params import Params
from zenswarm.scenario import Scenario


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

    @classmethod
    def of(
        cls,
        scenario: Scenario,
        *,
        engine: str,
        params: Params,
        position: F64,
        velocity: F64,
        arrival_time: dict[str, float | None],
    ) -> Trajectory:
        """The run of `scenario` flown with `params` by `engine`, one row of `position`/`velocity`
        per step from step 0: the UAVs' ids, swarm labels, types and targets come from the scenario
        (canonical order), the sample times are k·dt for row k."""
        uavs = scenario.uavs
        return cls(
            scenario=scenario.name,
            engine=engine,
            params=params,
            t=np.arange(len(position), dtype=np.float64) * params.dt,
            ids=[u.id for u in uavs],
            swarm=[u.swarm for u in uavs],
            uav_type=[u.uav_type for u in uavs],
            target=np.array([u.target for u in uavs], dtype=np.float64).reshape(-1, 3),
            position=position,
            velocity=velocity,
            arrival_time=arrival_time,
        )

    @property
    def steps(self) -> int:
        return len(self.t) - 1
