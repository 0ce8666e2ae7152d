"""Arrival: when a swarm has reached its end point, and how long before one can.

Distances in m, speeds in m/s. Both runtimes use these functions on the same snapshot, so they
drop an arrived swarm on the same step.
"""

from __future__ import annotations

import numpy as np

from zenswarm.model import Fleet
from zenswarm.params import Params
from zenswarm.vectors import F64, I64, norm, sum_per_focal


def speed_bound(vel: F64, p: Params) -> float:
    """A speed [m/s] no UAV of velocities `vel` (M, 3) will ever exceed: the constraints are convex,
    so a UAV flies at most max(v0, its speed now); 1 % is added for rounding."""
    speeds = np.sqrt((vel * vel).sum(axis=1)) if len(vel) else np.zeros(1)
    return 1.01 * max(p.v0, float(speeds.max()))


def steps_before_arrival(goal_distance: F64, v_bound: float, p: Params) -> int:
    """Steps (≥ 1) before any swarm can be within `goal_radius`, its centroid now `goal_distance`
    [m] (per UAV, `swarm_goal_distance`) from its end point and moving at most `v_bound` [m/s].
    Both runtimes skip the arrival test meanwhile (its answer is known), while the fleet keeps its members."""
    return max(int((float(goal_distance.min()) - p.goal_radius) / (v_bound * p.dt)), 1)


def swarm_goal_distance(fleet: Fleet, inverse: I64 | None = None) -> F64:
    """Per UAV: the distance [m] from its swarm's centroid to its end point; a swarm has arrived
    when this is below `goal_radius`.

    Centroids are summed in fleet (canonical) order, so every runtime gets the same answer.
    `inverse` optionally gives each UAV's swarm as 0..S−1 (`np.unique(fleet.swarm, return_inverse=True)[1]`),
    which a caller stepping the same fleet repeatedly can compute once.
    """
    if inverse is None:
        inverse = np.unique(fleet.swarm, return_inverse=True)[1]
    count = np.bincount(inverse)  # its length is the number of swarms, max(inverse) + 1
    n_swarms = len(count)
    centroid = sum_per_focal(inverse, fleet.pos.T, n_swarms) / count
    return norm(centroid.take(inverse, axis=1) - fleet.goal.T)
