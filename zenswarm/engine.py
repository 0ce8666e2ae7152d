"""The in-process engine: every UAV of a scenario stepped together, vectorised with NumPy.

It calls `zenswarm.model.decide` with all active UAVs as focal, so one UAV's arithmetic is the same
as in its own process. Candidate pairs come from a dense enumeration (small N) or a KD-tree
(large N); both give the same pairs in the same order, so the results are bit-equal.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from zenswarm.model import F64, I64, Fleet, decide, dense_pairs, swarm_arrived
from zenswarm.params import Params
from zenswarm.scenario import Scenario
from zenswarm.trajectory import Trajectory

Neighbours = Literal["auto", "dense", "kdtree"]
DENSE_MAX_N = 64
"""Above this many active UAVs, `auto` finds candidate pairs with a KD-tree."""


def interaction_range(p: Params) -> float:
    """The largest distance at which any pair term can be non-zero [m]."""
    return max(p.D_safe1, p.D_safe2, p.d_sep, p.d0)


def candidate_pairs(pos: F64, p: Params, neighbours: Neighbours = "auto") -> tuple[I64, I64]:
    """Ordered pairs (i, j), sorted by (i, j), covering every pair within `interaction_range`."""
    n = len(pos)
    if neighbours == "dense" or (neighbours == "auto" and n <= DENSE_MAX_N):
        return dense_pairs(n, np.arange(n, dtype=np.int64))
    reach = interaction_range(p) * (1 + 1e-9) + 1e-9
    half = cKDTree(pos).query_pairs(reach, output_type="ndarray").astype(np.int64)
    i = np.concatenate([half[:, 0], half[:, 1]])
    j = np.concatenate([half[:, 1], half[:, 0]])
    order = np.argsort(i * n + j, kind="stable")
    return i[order], j[order]


class Engine:
    """Steps a scenario; `state()` and `step()` are exposed for tests and the distributed twin."""

    def __init__(self, scenario: Scenario, neighbours: Neighbours = "auto") -> None:
        self.scenario = scenario
        self.params = scenario.params
        self.neighbours: Neighbours = neighbours
        fleet = scenario.fleet()
        self.fleet = fleet
        self.pos = fleet.pos.copy()
        self.vel = fleet.vel.copy()
        n = len(self.pos)
        self.active = np.ones(n, dtype=np.bool_)
        self.latched = np.zeros((n, n), dtype=np.bool_)
        self.step_count = 0
        labels = scenario.labels
        self.arrival_time: dict[str, float | None] = dict.fromkeys(labels)

    @property
    def done(self) -> bool:
        over = self.step_count * self.params.dt >= self.params.t_max - 1e-9
        return over or not self.active.any()

    def step(self) -> None:
        """Advance all active UAVs by one `dt` (model.md §3.7), then remove arrived swarms."""
        p = self.params
        g = np.flatnonzero(self.active)
        sub = Fleet(
            self.pos[g], self.vel[g], self.fleet.swarm[g], self.fleet.goal[g], self.fleet.fixed_wing[g]
        )
        pi, pj = candidate_pairs(sub.pos, p, self.neighbours)
        focal = np.arange(len(g), dtype=np.int64)
        decision = decide(sub, focal, pi, pj, self.latched[g[pi], g[pj]], p)
        self.latched[:] = False
        self.latched[g[pi], g[pj]] = decision.latched
        self.vel[g] = decision.vel
        self.pos[g] = self.pos[g] + decision.vel * p.dt
        self.step_count += 1
        self._remove_arrived(g)

    def _remove_arrived(self, g: I64) -> None:
        sub = Fleet(
            self.pos[g], self.vel[g], self.fleet.swarm[g], self.fleet.goal[g], self.fleet.fixed_wing[g]
        )
        arrived = swarm_arrived(sub, self.params)
        if not arrived.any():
            return
        labels = self.scenario.labels
        for code in np.unique(sub.swarm[arrived]):
            self.arrival_time[labels[int(code)]] = self.step_count * self.params.dt
        gone = g[arrived]
        self.active[gone] = False
        self.latched[gone, :] = False
        self.latched[:, gone] = False


def simulate(
    scenario: Scenario,
    *,
    neighbours: Neighbours = "auto",
    on_step: Callable[[int, int], None] | None = None,
) -> Trajectory:
    """Run `scenario` to arrival of every swarm or `t_max`; `on_step(step, total)` reports progress."""
    engine = Engine(scenario, neighbours)
    p = scenario.params
    total = round(p.t_max / p.dt)
    n = len(engine.pos)
    positions = np.full((total + 1, n, 3), np.nan)
    velocities = np.full((total + 1, n, 3), np.nan)
    positions[0], velocities[0] = engine.pos, engine.vel
    while not engine.done:
        engine.step()
        k = engine.step_count
        a = engine.active
        positions[k, a], velocities[k, a] = engine.pos[a], engine.vel[a]
        # the step on which a swarm arrives is recorded: its last position is inside the goal radius
        just_left = ~a & np.isnan(positions[k, :, 0]) & ~np.isnan(positions[k - 1, :, 0])
        positions[k, just_left], velocities[k, just_left] = engine.pos[just_left], engine.vel[just_left]
        if on_step is not None:
            on_step(k, total)
    steps = engine.step_count
    return Trajectory(
        scenario=scenario.name,
        engine="numpy",
        params=p,
        t=np.arange(steps + 1) * p.dt,
        ids=scenario.ids,
        swarm=[u.swarm for u in scenario.uavs],
        uav_type=[u.uav_type for u in scenario.uavs],
        target=np.array([u.target for u in scenario.uavs], dtype=np.float64).reshape(-1, 3),
        position=positions[: steps + 1],
        velocity=velocities[: steps + 1],
        arrival_time=engine.arrival_time,
    )
