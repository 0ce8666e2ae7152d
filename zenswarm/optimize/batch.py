"""Batched evaluator: many scenes stepped together as one stacked fleet, one `decide` call per step.

Scene s occupies rows `offset[s] : offset[s] + n_s` of the stacked fleet; its swarm codes are shifted
so that every swarm of the stack has its own code (the order within a scene, which the overtaking
tie-break uses, is kept). Candidate pairs are the dense pairs of each scene, shifted by the offset:
the concatenation stays sorted by (i, j) and a UAV sees exactly the pairs, in the same order, that it
sees when its scene runs alone. `decide` sums pair terms per focal UAV in pair order, so each scene's
trajectory is bit-equal to `zenswarm.engine.simulate` of that scene (tested).

Arrived swarms leave the stack as in the engine (neither stepped nor sensed); a scene stops at its own
`t_max`. Physics comes only from `zenswarm.model` (`decide`, `swarm_goal_distance`); this module only
does the bookkeeping.

**Per-row parameters.** All rows of one stack share one `Params`. `_step_velocities` is the only place
that calls the model, so switching to per-row weights (the planned `forces`/`combine` split) is local.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from zenswarm.model import F64, I64, Bool, Fleet, decide, dense_pairs, swarm_goal_distance
from zenswarm.params import Params
from zenswarm.scenario import Scenario
from zenswarm.trajectory import Trajectory


@dataclass(slots=True)
class BatchStats:
    """Work done by batched runs: decide calls (steps), agent-steps, wall and CPU time [s], UAVs."""

    calls: int = 0
    agent_steps: int = 0
    wall_s: float = 0.0
    uavs: int = 0
    cpu_s: float = 0.0

    def add(self, other: BatchStats) -> None:
        self.calls += other.calls
        self.agent_steps += other.agent_steps
        self.wall_s += other.wall_s
        self.uavs += other.uavs
        self.cpu_s += other.cpu_s


@dataclass(slots=True)
class _Stack:
    """Static structure of the stacked scenes."""

    fleet: Fleet
    offsets: I64  # (S + 1,)
    horizon: I64  # (S,) maximum steps per scene
    pair_i: I64
    pair_j: I64
    scene_of: I64  # (N,)
    labels: list[list[str]] = field(default_factory=list)


def _build(scenarios: list[Scenario]) -> _Stack:
    fleets = [sc.fleet() for sc in scenarios]
    sizes = np.array([len(f.pos) for f in fleets], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    swarm_shift = np.concatenate([[0], np.cumsum([len(sc.labels) for sc in scenarios])]).astype(np.int64)
    fleet = Fleet(
        pos=np.concatenate([f.pos for f in fleets]),
        vel=np.concatenate([f.vel for f in fleets]),
        swarm=np.concatenate([f.swarm + swarm_shift[s] for s, f in enumerate(fleets)]),
        goal=np.concatenate([f.goal for f in fleets]),
        fixed_wing=np.concatenate([f.fixed_wing for f in fleets]),
    )
    pi_parts, pj_parts = [], []
    for s, n in enumerate(sizes):
        i, j = dense_pairs(int(n), np.arange(int(n), dtype=np.int64))
        pi_parts.append(i + offsets[s])
        pj_parts.append(j + offsets[s])
    horizon = np.array([round(sc.params.t_max / sc.params.dt) for sc in scenarios], dtype=np.int64)
    scene_of = np.repeat(np.arange(len(scenarios), dtype=np.int64), sizes)
    return _Stack(
        fleet=fleet,
        offsets=offsets,
        horizon=horizon,
        pair_i=np.concatenate(pi_parts).astype(np.int64),
        pair_j=np.concatenate(pj_parts).astype(np.int64),
        scene_of=scene_of,
        labels=[sc.labels for sc in scenarios],
    )


def _step_velocities(
    fleet: Fleet, focal: I64, pi: I64, pj: I64, latched: Bool, p: Params
) -> tuple[F64, Bool]:
    """New velocities (len(focal), 3) [m/s] and pair latches: the single call into the model."""
    d = decide(fleet, focal, pi, pj, latched, p)
    return d.vel, d.latched


def run_batch(scenarios: list[Scenario], params: Params, stats: BatchStats | None = None) -> list[Trajectory]:
    """Fly every scenario with `params` (each keeps its own t_max), stacked; one Trajectory per scene.

    `params` must share dt with the scenes; the scenes' own params supply only t_max.
    """
    if not scenarios:
        return []
    t0, c0 = time.perf_counter(), time.process_time()
    for sc in scenarios:
        if sc.params.dt != params.dt:
            raise ValueError(f"scene {sc.name} has dt {sc.params.dt}, params have {params.dt}")
    st = _build(scenarios)
    f0 = st.fleet
    n_tot = len(f0.pos)
    pos, vel = f0.pos.copy(), f0.vel.copy()
    active = np.ones(n_tot, dtype=np.bool_)
    scene_alive = np.ones(len(scenarios), dtype=np.bool_)
    steps_done = np.zeros(len(scenarios), dtype=np.int64)
    total = int(st.horizon.max())
    positions = np.full((total + 1, n_tot, 3), np.nan)
    velocities = np.full((total + 1, n_tot, 3), np.nan)
    positions[0], velocities[0] = pos, vel
    latched_full = np.zeros(len(st.pair_i), dtype=np.bool_)
    arrival: list[dict[str, float | None]] = [dict.fromkeys(lab) for lab in st.labels]
    speeds = np.sqrt((vel * vel).sum(axis=1))
    v_bound = 1.01 * max(params.v0, float(speeds.max()))
    next_check = 1
    changed = True
    calls = agent_steps = 0
    k = 0
    no_one = np.zeros(n_tot, dtype=np.bool_)  # shared "nobody leaves", never written
    end_step = st.horizon.copy()  # the step at which each scene stops at the latest
    next_end = int(end_step.min())
    sel = focal = pi = pj = np.empty(0, dtype=np.int64)
    while scene_alive.any():
        if changed:
            focal = np.flatnonzero(active)
            sel = np.flatnonzero(active[st.pair_i] & active[st.pair_j])
            pi, pj = st.pair_i[sel], st.pair_j[sel]
            inverse = np.unique(f0.swarm[focal], return_inverse=True)[1]
            changed = False
        fleet = Fleet(pos, vel, f0.swarm, f0.goal, f0.fixed_wing)
        new_vel, new_latch = _step_velocities(fleet, focal, pi, pj, latched_full[sel], params)
        latched_full[:] = False
        latched_full[sel] = new_latch
        new_pos = pos[focal] + new_vel * params.dt
        vel[focal] = new_vel
        pos[focal] = new_pos
        k += 1
        calls += 1
        agent_steps += len(focal)
        positions[k, focal], velocities[k, focal] = new_pos, new_vel
        leaving = no_one
        if k >= next_check:  # arrival (as the engine: only when a centroid can have reached its goal)
            sub = Fleet(new_pos, new_vel, f0.swarm[focal], f0.goal[focal], f0.fixed_wing[focal])
            dist = swarm_goal_distance(sub, inverse)
            arrived = dist < params.goal_radius
            if arrived.any():
                for code in np.unique(sub.swarm[arrived]):
                    s = int(st.scene_of[focal[np.flatnonzero(sub.swarm == code)[0]]])
                    label = st.labels[s][int(code) - int(f0.swarm[st.offsets[s] : st.offsets[s + 1]].min())]
                    arrival[s][label] = k * params.dt
                leaving = np.zeros(n_tot, dtype=np.bool_)
                leaving[focal[arrived]] = True
            else:
                next_check = k + max(int((float(dist.min()) - params.goal_radius) / (v_bound * params.dt)), 1)
        # scenes that end now: every swarm arrived, or t_max reached (checked only when one can end)
        if k >= next_end or leaving is not no_one:
            still = active & ~leaving
            for s in np.flatnonzero(scene_alive).tolist():
                a, b = int(st.offsets[s]), int(st.offsets[s + 1])
                if not still[a:b].any() or k * params.dt >= st.horizon[s] * params.dt - 1e-9:
                    scene_alive[s] = False
                    steps_done[s] = k
                    if leaving is no_one:
                        leaving = np.zeros(n_tot, dtype=np.bool_)
                    leaving[a:b] |= active[a:b]
                    end_step[s] = k
            alive_ends = end_step[scene_alive]
            next_end = int(alive_ends.min()) if len(alive_ends) else k + 1
        if leaving is not no_one:
            active &= ~leaving
            changed = True
            next_check = k + 1
    out = []
    for s, sc in enumerate(scenarios):
        a, b, n_s = st.offsets[s], st.offsets[s + 1], int(steps_done[s])
        p_s = params.with_overrides({"t_max": sc.params.t_max}, source=sc.name)
        out.append(
            Trajectory(
                scenario=sc.name,
                engine="numpy-batch",
                params=p_s,
                t=np.arange(n_s + 1, dtype=np.float64) * params.dt,
                ids=sc.ids,
                swarm=[u.swarm for u in sc.uavs],
                uav_type=[u.uav_type for u in sc.uavs],
                target=np.array([u.target for u in sc.uavs], dtype=np.float64).reshape(-1, 3),
                position=positions[: n_s + 1, a:b].copy(),
                velocity=velocities[: n_s + 1, a:b].copy(),
                arrival_time=arrival[s],
            )
        )
    if stats is not None:
        stats.add(BatchStats(calls, agent_steps, time.perf_counter() - t0, n_tot, time.process_time() - c0))
    return out
