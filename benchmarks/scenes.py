"""Generated multi-swarm scenes at constant density, for benchmarks and equivalence tests.

Swarms of `swarm_size` UAVs (a jittered square formation with `spacing` m between members) sit on a
square grid `grid` m apart. Neighbours in a row fly towards each other (east/west, a checkerboard) and
odd rows are turned by 30°, so swarms meet head-on and cross, and the inter-swarm CPA rule is
exercised from about 10 s on. Density stays constant with N.
"""

from __future__ import annotations

import math

import numpy as np

from zenswarm.model import canonical_order
from zenswarm.params import Params
from zenswarm.scenario import Scenario, Uav, UavType


def grid_scene(
    n: int,
    *,
    swarm_size: int = 10,
    spacing: float = 20.0,
    grid: float = 200.0,
    seed: int = 0,
    quadrotor_every: int = 0,
    params: Params | None = None,
) -> Scenario:
    """`n` UAVs in ⌈n/swarm_size⌉ swarms; every `quadrotor_every`-th swarm is quadrotor (0: none)."""
    rng = np.random.default_rng(seed)
    n_swarms = math.ceil(n / swarm_size)
    cols = math.ceil(math.sqrt(n_swarms))
    side = math.ceil(math.sqrt(swarm_size))
    speed = (params or Params()).v0
    uavs: list[Uav] = []
    for s in range(n_swarms):
        gx, gy = s % cols, s // cols
        heading = (0.0 if (gx + gy) % 2 == 0 else math.pi) + (math.pi / 6 if gy % 2 else 0.0)
        hx, hy = math.cos(heading), math.sin(heading)
        centre = np.array([gx * grid, gy * grid, 50.0])
        target = (float(centre[0] + 3000.0 * hx), float(centre[1] + 3000.0 * hy), 50.0)
        uav_type: UavType = "quadrotor" if quadrotor_every and s % quadrotor_every == 0 else "fixed_wing"
        label = f"S{s:04d}"
        for m in range(min(swarm_size, n - s * swarm_size)):
            offset = np.array([(m % side) - (side - 1) / 2, (m // side) - (side - 1) / 2, 0.0]) * spacing
            pos = centre + offset + rng.uniform(-3.0, 3.0, 3)
            vel = (speed * hx, speed * hy, 0.0)
            uavs.append(Uav(f"uav{len(uavs) + 1}", label, uav_type, target, (pos[0], pos[1], pos[2]), vel))
    order = canonical_order([u.id for u in uavs])
    return Scenario(
        name=f"grid-{n}",
        description=f"{n} UAVs in {n_swarms} swarms on a {grid:g} m grid",
        params=params or Params(),
        uavs=tuple(uavs[k] for k in order),
        seed=seed,
    )
