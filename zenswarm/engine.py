"""The in-process engine: every UAV of a scenario stepped together, vectorised with NumPy.

It calls `zenswarm.model.decide` with all active UAVs as focal, so one UAV's arithmetic is the same
as in its own process. Candidate pairs come from a dense enumeration (small N) or a KD-tree
(large N); the KD-tree pairs are the in-range subset of the dense pairs in the same order, and
`decide` drops out-of-range pairs before any sum, so the results are bit-equal.

With imperfect links (`scenario.comm`, `zenswarm.comm`) every UAV decides from its own view of the
others, as in its own process: `zenswarm.views` computes all views, stacked one block per UAV, and
`decide` runs once per step on them; each UAV tests arrival on its view.

Run it with OPENBLAS_NUM_THREADS=1: nothing here uses BLAS, and idle BLAS threads only cost.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Literal

import numpy as np

from zenswarm.arrival import speed_bound, steps_before_arrival, swarm_goal_distance
from zenswarm.compiled import decide, engine_path, run_steps, supports
from zenswarm.model import F64, I64, Bool, Fleet, dense_pairs
from zenswarm.params import Params
from zenswarm.scenario import Scenario
from zenswarm.trajectory import Trajectory
from zenswarm.views import Blocks, CommViews, arrivals

Neighbours = Literal["auto", "dense", "kdtree"]
DENSE_MAX_N = 64
"""Above this many active UAVs, `auto` finds candidate pairs with a KD-tree."""


def interaction_range(p: Params) -> float:
    """The largest distance at which any pair term can be non-zero [m]: the model's ranges and the
    avoidance rule's own (`AvoidanceParams.reach`, such as vo's hull and mate guard)."""
    return max(p.D_safe1, p.D_safe2, p.d_sep, p.d0, float(p.avoidance.reach))


def pair_reach(p: Params) -> float:
    """`interaction_range` with a margin for rounding [m]: the radius candidate pairs are found within."""
    return interaction_range(p) * (1 + 1e-9) + 1e-9


def _use_dense(n: int, neighbours: Neighbours) -> bool:
    return neighbours == "dense" or (neighbours == "auto" and n <= DENSE_MAX_N)


@lru_cache(maxsize=64)
def _dense_pairs_cached(n: int) -> tuple[I64, I64]:
    """`dense_pairs` of all n UAVs, computed once per n; the arrays are read-only."""
    i, j = dense_pairs(n, np.arange(n, dtype=np.int64))
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def candidate_pairs(pos: F64, p: Params, neighbours: Neighbours = "auto") -> tuple[I64, I64]:
    """Ordered pairs (i, j), sorted by (i, j), covering every pair within `interaction_range`.

    The dense pairs are cached per N and returned read-only.
    """
    n = len(pos)
    if _use_dense(n, neighbours):
        return _dense_pairs_cached(n)
    from scipy.spatial import cKDTree  # only the NumPy path above DENSE_MAX_N needs it (import: ~0.2 s)

    reach = pair_reach(p)
    half = (
        cKDTree(pos, balanced_tree=False)
        .query_pairs(reach, output_type="ndarray")
        .astype(np.int64, copy=False)
    )
    a, b = half[:, 0], half[:, 1]
    keys = np.concatenate([a * n + b, b * n + a])  # both orientations; keys are unique
    keys.sort()
    i = keys // n
    return i, keys - i * n


class Engine:
    """Steps a scenario with `step()`; tests and the distributed twin read `pos`, `vel`, `active` and
    `latched()` directly.

    `pos`/`vel` are (N, 3) over all UAVs of the scenario and updated in place; an arrived UAV keeps
    its last state. CPA latches are kept as the sorted keys i·N + j (scenario indices) of the
    latched pairs, so the memory is O(latched pairs), not O(N²).
    """

    def __init__(self, scenario: Scenario, neighbours: Neighbours = "auto", path: str | None = None) -> None:
        self.scenario = scenario
        self.params = scenario.params
        self.neighbours: Neighbours = neighbours
        fleet = scenario.fleet()
        # the step: "compiled" or "numpy"
        self.path = engine_path(len(fleet.pos), self.params.max_steps, self.params) if path is None else path
        self.fleet = fleet
        self.pos = fleet.pos.copy()
        self.vel = fleet.vel.copy()
        n = len(self.pos)
        self.active = np.ones(n, dtype=np.bool_)
        self.latch_keys: I64 = np.empty(0, dtype=np.int64)
        self.step_count = 0
        self.max_steps = self.params.max_steps  # the run reaches t_max after this many steps
        # Arrival is checked only when it is possible: a centroid moves at most v_max·dt per step, and
        # no UAV ever flies faster than max(v0, its initial speed) (the constraints are convex).
        self._v_bound = speed_bound(self.vel, self.params)
        self._next_arrival_check = 1
        labels = scenario.labels
        self.arrival_time: dict[str, float | None] = dict.fromkeys(labels)
        self._on_active_changed()
        self._views: CommViews | None = None
        self._blocks: Blocks | None = None
        if not scenario.comm.perfect:
            self._views = CommViews(scenario.comm, [scenario.comm_seed], self.params.dt, [n])
            self._views.exchange(0, self.pos, self.vel, self.active)
            self._blocks = self._views.blocks(0, self.pos, self.vel, self.active)

    def _on_active_changed(self) -> None:
        """Cache what depends only on the set of active UAVs."""
        f = self.fleet
        g = np.flatnonzero(self.active)
        self._g = g
        self._all_active = len(g) == len(self.active)
        self._static = (f.swarm[g], f.goal[g], f.fixed_wing[g])
        self._focal = np.arange(len(g), dtype=np.int64)
        self._swarm_index = np.unique(f.swarm[g], return_inverse=True)[1]
        self._dense: tuple[I64, I64, I64] | None = None

    @property
    def all_active(self) -> bool:
        return self._all_active

    @property
    def done(self) -> bool:
        return self.step_count >= self.max_steps or len(self._g) == 0

    def latched(self) -> Bool:
        """The CPA latches as a dense (N, N) matrix [i, j] (for inspection; O(N²) memory)."""
        n = len(self.active)
        out = np.zeros(n * n, dtype=np.bool_)
        out[self.latch_keys] = True
        return out.reshape(n, n)

    def _pairs(self, pos: F64) -> tuple[I64, I64, I64]:
        """Candidate pairs (i, j) of the active set and their keys i·N + j in scenario indices."""
        if _use_dense(len(pos), self.neighbours):
            if self._dense is None:  # fixed while the active set does not change
                pi, pj = _dense_pairs_cached(len(pos))
                self._dense = (pi, pj, self._keys(pi, pj))
            return self._dense
        pi, pj = candidate_pairs(pos, self.params, "kdtree")
        return pi, pj, self._keys(pi, pj)

    def _keys(self, pi: I64, pj: I64) -> I64:
        g, n = self._g, len(self.active)
        return pi * n + pj if self._all_active else g[pi] * n + g[pj]

    def _latched_of(self, keys: I64) -> Bool:
        """Previous-step latch of each pair key (`keys` sorted): the latched keys are looked up in them."""
        out = np.zeros(len(keys), dtype=np.bool_)
        lk = self.latch_keys
        if len(lk) and len(keys):
            at = np.minimum(np.searchsorted(keys, lk), len(keys) - 1)
            out[at[keys[at] == lk]] = True
        return out

    def step(self) -> None:
        """Advance all active UAVs by one `dt` (docs/spec/model.md §3.7), then remove arrived swarms."""
        if self._views is not None:
            self._step_with_views()
            return
        p = self.params
        g = self._g
        pos, vel = (self.pos, self.vel) if self._all_active else (self.pos[g], self.vel[g])
        sub = Fleet(pos, vel, *self._static)
        pi, pj, keys = self._pairs(pos)
        decision = decide(sub, self._focal, pi, pj, self._latched_of(keys), p, path=self.path)
        self.latch_keys = keys[decision.latched]
        new_pos = pos + decision.vel * p.dt
        if self._all_active:
            self.vel[...] = decision.vel
            self.pos[...] = new_pos
        else:
            self.vel[g] = decision.vel
            self.pos[g] = new_pos
        self.step_count += 1
        if self.step_count >= self._next_arrival_check:
            self._remove_arrived(Fleet(new_pos, decision.vel, *self._static))

    @property
    def compiled_steps(self) -> bool:
        """Whether `advance` flies several steps per compiled call (compiled path, perfect links)."""
        return self.path == "compiled" and self._views is None and supports(self.params)

    def advance(self, steps: int, out_pos: F64 | None = None, out_vel: F64 | None = None) -> int:
        """Fly up to `steps` steps (≥ 1), as many `step()` calls would, and return how many were flown.

        On the compiled path with perfect links the steps up to the next possible arrival run in
        one compiled call (bit-equal to `step()`); otherwise one `step()`. The states of the UAVs
        that flew are written to the rows of out_pos/out_vel (≥ K, N, 3) when given.
        """
        if not self.compiled_steps:
            flying = self.active.copy()
            self.step()
            if out_pos is not None and out_vel is not None:
                out_pos[0, flying], out_vel[0, flying] = self.pos[flying], self.vel[flying]
            return 1
        p, g, n = self.params, self._g, len(self.active)
        k = max(1, min(steps, self.max_steps - self.step_count, self._next_arrival_check - self.step_count))
        m = len(g)
        pos = np.ascontiguousarray(self.pos[g])
        vel = np.ascontiguousarray(self.vel[g])
        lk = self.latch_keys
        if not self._all_active:  # latch keys in the active set's own indices (the order is kept)
            local = np.full(n, -1, dtype=np.int64)
            local[g] = np.arange(m, dtype=np.int64)
            lk = local[lk // n] * m + local[lk % n]
        direct = self._all_active and out_pos is not None and out_vel is not None
        rec_pos = out_pos[:k] if direct and out_pos is not None else np.empty((k, m, 3))
        rec_vel = out_vel[:k] if direct and out_vel is not None else np.empty((k, m, 3))
        reach = pair_reach(p)
        lk = run_steps(pos, vel, self._static, lk, _use_dense(m, self.neighbours), reach, p, rec_pos, rec_vel)
        self.latch_keys = lk if self._all_active else g[lk // m] * n + g[lk % m]
        self.pos[g], self.vel[g] = pos, vel
        if not direct and out_pos is not None and out_vel is not None:
            out_pos[:k, g], out_vel[:k, g] = rec_pos, rec_vel
        self.step_count += k
        if self.step_count >= self._next_arrival_check:
            self._remove_arrived(Fleet(pos, vel, *self._static))
        return k

    def _step_with_views(self) -> None:
        """`step` under imperfect links: each UAV decides from its own view (`zenswarm.views`),
        then the new states are broadcast and each UAV tests arrival on its new view."""
        p, f, views, blocks = self.params, self.fleet, self._views, self._blocks
        assert views is not None
        assert blocks is not None
        n = len(self.active)
        uav = blocks.uav
        fleet = Fleet(blocks.pos, blocks.vel, f.swarm[uav], f.goal[uav], f.fixed_wing[uav], blocks.age)
        pi, pj = blocks.pairs()
        keys = uav[pi] * n + uav[pj]
        decision = decide(fleet, blocks.own_row, pi, pj, self._latched_of(keys), p, path=self.path)
        self.latch_keys = keys[decision.latched]
        g = blocks.receiver
        self.vel[g] = decision.vel
        self.pos[g] = blocks.pos[blocks.own_row] + decision.vel * p.dt
        self.step_count += 1
        k = self.step_count
        views.exchange(k, self.pos, self.vel, self.active)
        self._blocks = self._arrive_in_views(views.blocks(k, self.pos, self.vel, self.active))

    def _arrive_in_views(self, blocks: Blocks) -> Blocks:
        """Each UAV's arrival test on its own view (`zenswarm.views.arrivals`): a UAV whose swarm
        arrived in its view leaves; arrived peers leave its view for good. Returns the views the
        next decisions use."""
        assert self._views is not None
        f = self.fleet
        leaving, peer = arrivals(blocks, f.swarm, f.goal, self.params.goal_radius)
        if not (leaving.any() or peer.any()):
            return blocks
        self._views.forgotten[blocks.link[peer]] = True
        if leaving.any():
            labels = self.scenario.labels
            gone = blocks.receiver[leaving]
            for code in sorted(set(f.swarm[gone].tolist())):  # (plain np.unique imports numpy.ma)
                if self.arrival_time[labels[code]] is None:
                    self.arrival_time[labels[code]] = self.step_count * self.params.dt
            self.active[gone] = False
            self._on_active_changed()
        return blocks.subset(~peer, ~leaving)

    def _remove_arrived(self, sub: Fleet) -> None:
        """Deactivate the swarms whose centroid is within `goal_radius` (`swarm_goal_distance`)."""
        p = self.params
        dist = swarm_goal_distance(sub, self._swarm_index)
        arrived = dist < p.goal_radius
        if not arrived.any():
            self._next_arrival_check = self.step_count + steps_before_arrival(dist, self._v_bound, p)
            return
        labels = self.scenario.labels
        for code in sorted(set(sub.swarm[arrived].tolist())):  # (np.unique would import numpy.ma: 20 ms)
            self.arrival_time[labels[code]] = self.step_count * p.dt
        gone = self._g[arrived]
        self.active[gone] = False
        n = len(self.active)
        lk = self.latch_keys
        self.latch_keys = lk[self.active[lk // n] & self.active[lk % n]]
        self._on_active_changed()


def simulate(
    scenario: Scenario,
    *,
    neighbours: Neighbours = "auto",
    on_step: Callable[[int, int], None] | None = None,
    path: str | None = None,
) -> Trajectory:
    """Run `scenario` to arrival of every swarm or `t_max`; `on_step(step, total)` reports progress.

    `path` is the step ("compiled" or "numpy"; `zenswarm.compiled.engine_path` if None)."""
    engine = Engine(scenario, neighbours, path)
    p = scenario.params
    total = engine.max_steps
    n = len(engine.pos)
    positions = np.full((total + 1, n, 3), np.nan)
    velocities = np.full((total + 1, n, 3), np.nan)
    positions[0], velocities[0] = engine.pos, engine.vel
    while not engine.done:
        # UAVs that flew a step are recorded, so the step on which a swarm arrives is kept
        # (its last sample is inside the goal radius); afterwards its rows stay NaN
        k0 = engine.step_count
        flown = engine.advance(total - k0, positions[k0 + 1 :], velocities[k0 + 1 :])
        if on_step is not None:
            for k in range(k0 + 1, k0 + flown + 1):
                on_step(k, total)
    steps = engine.step_count
    return Trajectory.of(
        scenario,
        engine="numpy",
        params=p,
        position=positions[: steps + 1],
        velocity=velocities[: steps + 1],
        arrival_time=engine.arrival_time,
    )
