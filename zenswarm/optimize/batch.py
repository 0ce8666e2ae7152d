"""Batched evaluator: all (candidate, scene) blocks of a generation stepped as one fleet per `decide` call.

A *block* is one scene flown with one candidate's `Params`. Blocks whose parameters differ only in
the per-row gains of `zenswarm.model.Gains` (w1..w4, k, the avoidance rule's `row_gains` such as the
paper rule's k_cpa; and t_max, which each block keeps for itself) share one *stack*; parameters
that change pair sets or thresholds (d_sep, D_safe2, tau_h, the paper rule's m_on, m_off,
sin_min, …) cannot vary per row, so blocks are grouped by those (`structure_key`): one
stack per distinct group, i.e. one stack for a whole generation of a weights-only run.

Block b occupies consecutive rows of its stack; its swarm codes are shifted so that every swarm of the
stack has its own code (the order within a block, which the overtaking tie-break uses, is kept).
Candidate pairs are the dense pairs of each block, shifted by its offset: the concatenation stays
sorted by (i, j) and a UAV sees exactly the pairs, in the same order, that it sees when its scene runs
alone. `decide` sums pair terms per focal UAV in pair order and each row's gains are the same IEEE
operands as that candidate's scalars, so every block's trajectory is bit-equal to
`zenswarm.engine.simulate` of that scene with that candidate's `Params` (tested).

Blocks with imperfect links (`scenario.comm`, equal within a stack; each block its own seed) fly
as the engine flies them (`zenswarm.engine.Engine`, `zenswarm.views`): one view block per UAV, the
views of every block's UAVs stacked into one `decide` per step, each UAV testing arrival on its
own view; bit-equal to `simulate` too (tested).

On the compiled path (`compiled.default_path`, a shipped rule) the steps between two arrival checks
or block ends fly in one compiled call (`compiled.run_stack_steps`: the same `decide` per step, on
a Verlet list of those pairs within the interaction range + `SKIN_M`, which holds every pair that
can get a term, in the same order), bit-equal to stepping with `decide` on all the pairs from
Python, which the NumPy path does.

Only the flying rows are passed to `decide` (the stack is compacted whenever a swarm arrives or a block
ends). Arrival is decided per swarm with `swarm_goal_distance` over the flying rows in canonical order,
which sums each swarm's centroid exactly as the engine does; an arrived swarm is neither stepped nor
sensed, and its rows are NaN after the arrival sample (as `simulate` writes them). Each block stops at
its own t_max; CPA latches are kept per pair, so per block. Physics comes only from `zenswarm.model`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import numpy as np

from zenswarm.arrival import swarm_goal_distance
from zenswarm.comm import CommParams
from zenswarm.compiled import decide, default_path, run_stack_steps, supports
from zenswarm.engine import pair_reach
from zenswarm.model import F64, I64, Fleet, Gains, dense_pairs
from zenswarm.params import Params, steps_of
from zenswarm.scenario import Scenario
from zenswarm.trajectory import Trajectory
from zenswarm.views import CommViews, arrivals

ROW_GAINS = ("w1", "w2", "w3", "w4", "k")
"""Model parameters that may differ between the blocks of one stack (per-row `Gains`); the
avoidance rule adds its own `row_gains` (the paper rule: `k_cpa`)."""


SKIN_M = 20.0
"""The skin of the compiled stack's Verlet lists [m] (`compiled.run_stack_steps`): the pairs
within the interaction range + 20 m, rebuilt after a UAV has flown 10 m (≈ 10-20 steps)."""

BUFFER_AGENT_STEPS = 1 << 20
"""Agent-steps per compiled call of a compacted stack, whose states go through a buffer (48 B each)."""


@dataclass(slots=True)
class BatchStats:
    """Work done by batched runs: decide calls (steps), agent-steps, wall and CPU time [s], UAVs."""

    calls: int = 0
    agent_steps: int = 0
    wall_s: float = 0.0
    uavs: int = 0
    cpu_s: float = 0.0
    stacks: int = 0

    def add(self, other: BatchStats) -> None:
        self.calls += other.calls
        self.agent_steps += other.agent_steps
        self.wall_s += other.wall_s
        self.uavs += other.uavs
        self.cpu_s += other.cpu_s
        self.stacks += other.stacks


def structure_key(p: Params) -> Params:
    """`p` with the per-row gains and t_max neutralised: blocks with equal keys can share a stack."""
    rule_key = msgspec.structs.replace(p.avoidance, **dict.fromkeys(p.rule.row_gains, 0.0))
    return msgspec.structs.replace(p, **dict.fromkeys(ROW_GAINS, 0.0), t_max=1.0, avoidance=rule_key)


def stack_key(sc: Scenario, p: Params) -> tuple[Params, CommParams | None]:
    """Blocks with equal keys share a stack: `structure_key` and the link conditions (None: perfect)."""
    return structure_key(p), None if sc.comm.perfect else sc.comm


def run_batch(
    scenarios: Sequence[Scenario], params: Params, stats: BatchStats | None = None
) -> list[Trajectory]:
    """Fly every scenario with `params` (each keeps its own t_max) in one stack; one Trajectory each."""
    return run_blocks([(sc, params) for sc in scenarios], stats)


def run_blocks(
    blocks: Sequence[tuple[Scenario, Params]], stats: BatchStats | None = None
) -> list[Trajectory]:
    """Fly each (scenario, params) block; blocks are grouped into stacks by `structure_key`.

    A block's params supply everything but t_max, which comes from its scenario. Trajectories are
    returned in block order.
    """
    groups: dict[tuple[Params, CommParams | None], list[int]] = {}
    for b, (sc, p) in enumerate(blocks):
        if sc.params.dt != p.dt:
            raise ValueError(f"scene {sc.name} has dt {sc.params.dt}, params have {p.dt}")
        groups.setdefault(stack_key(sc, p), []).append(b)
    out: list[Trajectory | None] = [None] * len(blocks)
    for (_, comm), members in groups.items():
        run = _run_stack if comm is None else _run_comm_stack
        for b, tr in zip(members, run([blocks[b] for b in members], stats), strict=True):
            out[b] = tr
    return [tr for tr in out if tr is not None]


def _gains(params: Sequence[Params], sizes: I64) -> Gains:
    w = np.array([[p.w1, p.w2, p.w3, p.w4] for p in params], dtype=np.float64).T  # (4, B)
    k = np.array([p.k for p in params], dtype=np.float64)
    rule = {name: np.array(values, dtype=np.float64) for name, values in _rule_gains(params).items()}
    return Gains(
        w=np.repeat(w, sizes, axis=1),
        k=np.repeat(k, sizes),
        rule={name: np.repeat(values, sizes) for name, values in rule.items()},
    )


def _rule_gains(params: Sequence[Params]) -> dict[str, list[float]]:
    """Per block, the effective values of the avoidance rule's `row_gains` (one rule per stack)."""
    out: dict[str, list[float]] = {}
    for p in params:
        for name, value in p.rule.gains(p.avoidance, p).items():
            out.setdefault(name, []).append(value)
    return out


def _run_stack(blocks: Sequence[tuple[Scenario, Params]], stats: BatchStats | None) -> list[Trajectory]:
    """Fly blocks that share a `structure_key` as one stacked fleet (see the module docstring)."""
    t0, c0 = time.perf_counter(), time.process_time()
    p = blocks[0][1]  # every scalar but the per-row gains is the same for all blocks
    dt = p.dt
    scenarios = [sc for sc, _ in blocks]
    fleets = [sc.fleet() for sc in scenarios]
    n_blocks = len(blocks)
    sizes = np.array([len(f.pos) for f in fleets], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    swarm_shift = np.concatenate([[0], np.cumsum([len(sc.labels) for sc in scenarios])]).astype(np.int64)
    n_tot = int(offsets[-1])
    swarm = np.concatenate([f.swarm + swarm_shift[b] for b, f in enumerate(fleets)]).astype(np.int64)
    goal = np.concatenate([f.goal for f in fleets])
    fixed_wing = np.concatenate([f.fixed_wing for f in fleets])
    gains = _gains([q for _, q in blocks], sizes)
    block_of_swarm = np.repeat(np.arange(n_blocks), [len(sc.labels) for sc in scenarios])
    pi_parts, pj_parts = [], []
    for b, n in enumerate(sizes.tolist()):
        i, j = dense_pairs(n, np.arange(n, dtype=np.int64))
        pi_parts.append(i + offsets[b])
        pj_parts.append(j + offsets[b])
    pair_i = np.concatenate(pi_parts).astype(np.int64)
    pair_j = np.concatenate(pj_parts).astype(np.int64)
    ends = np.array([steps_of(sc.params.t_max, dt) for sc in scenarios], dtype=np.int64)
    total = int(ends.max()) if n_blocks else 0

    pos_all = np.concatenate([f.pos for f in fleets])
    vel_all = np.concatenate([f.vel for f in fleets])
    # written as the rows fly; NaN only where a block's view needs it (`_nan_after_leaving`): the
    # pages of samples no block reads are never touched
    positions, velocities = _samples(total + 1, n_tot), _samples(total + 1, n_tot)
    positions[0], velocities[0] = pos_all, vel_all
    left_at = np.full(n_tot, total, dtype=np.int64)  # the step at which each row stopped flying
    active = np.repeat(ends > 0, sizes)
    alive = ends > 0
    steps_done = np.zeros(n_blocks, dtype=np.int64)
    latched_full = np.zeros(len(pair_i), dtype=np.bool_)
    arrival: list[dict[str, float | None]] = [dict.fromkeys(sc.labels) for sc in scenarios]
    speeds = np.sqrt((vel_all * vel_all).sum(axis=1)) if n_tot else np.zeros(1)
    v_bound = 1.01 * max(p.v0, float(speeds.max()) if n_tot else 0.0)
    calls = agent_steps = 0

    def compact() -> tuple[I64, I64, I64, Fleet, Gains, I64, I64]:
        rows = np.flatnonzero(active)
        sel = np.flatnonzero(active[pair_i] & active[pair_j])
        where = np.full(n_tot, -1, dtype=np.int64)
        where[rows] = np.arange(len(rows), dtype=np.int64)
        static = Fleet(pos_all[rows], vel_all[rows], swarm[rows], goal[rows], fixed_wing[rows])
        g = Gains(w=gains.w[:, rows], k=gains.k[rows], rule={n: v[rows] for n, v in gains.rule.items()})
        inverse = np.unique(static.swarm, return_inverse=True)[1].astype(np.int64)
        return rows, sel, where, static, g, inverse, where[pair_i[sel]]

    rows, sel, where, cur, g_rows, inverse, pi = compact()
    pj = where[pair_j[sel]]
    latched = latched_full[sel]
    focal = np.arange(len(rows), dtype=np.int64)
    pos, vel = cur.pos, cur.vel
    whole = len(rows) == n_tot
    multi_step = default_path() == "compiled" and supports(p)
    reach = pair_reach(p)
    k = 0
    next_check = 1
    next_end = int(ends[alive].min()) if alive.any() else 0
    while alive.any():
        if multi_step:  # the steps up to the next arrival check or block end in one compiled call
            m = len(rows)
            n_k = min(next_check, next_end) - k
            if not whole:  # the steps go through a buffer: at most `BUFFER_AGENT_STEPS` of them a call
                n_k = min(n_k, max(1, BUFFER_AGENT_STEPS // max(m, 1)))
            out_p = positions[k + 1 : k + 1 + n_k] if whole else np.empty((n_k, m, 3))
            out_v = velocities[k + 1 : k + 1 + n_k] if whole else np.empty((n_k, m, 3))
            static = (cur.swarm, cur.goal, cur.fixed_wing)
            latched = run_stack_steps(
                pos, vel, static, (pi, pj), latched, p, g_rows, out_p, out_v, reach=reach, skin=SKIN_M
            )
            if not whole:
                positions[k + 1 : k + 1 + n_k, rows], velocities[k + 1 : k + 1 + n_k, rows] = out_p, out_v
            k += n_k
            calls += n_k
            agent_steps += n_k * m
        else:
            fleet = Fleet(pos, vel, cur.swarm, cur.goal, cur.fixed_wing)
            d = decide(fleet, focal, pi, pj, latched, p, g_rows)
            latched = d.latched
            vel = d.vel
            pos = pos + vel * dt  # the engine's update: new_pos = pos + decision.vel * dt
            k += 1
            calls += 1
            agent_steps += len(rows)
            if whole:
                positions[k], velocities[k] = pos, vel
            else:
                positions[k, rows], velocities[k, rows] = pos, vel
        leaving: np.ndarray | None = None
        if k >= next_check:  # as the engine: only once some centroid can have reached its goal
            dist = swarm_goal_distance(Fleet(pos, vel, cur.swarm, cur.goal, cur.fixed_wing), inverse)
            arrived = dist < p.goal_radius
            if arrived.any():
                for code in np.unique(cur.swarm[arrived]).tolist():
                    b = int(block_of_swarm[code])
                    arrival[b][scenarios[b].labels[code - int(swarm_shift[b])]] = k * dt
                leaving = np.zeros(n_tot, dtype=np.bool_)
                leaving[rows[arrived]] = True
                next_check = k + 1
            else:
                next_check = k + max(int((float(dist.min()) - p.goal_radius) / (v_bound * dt)), 1)
        if k >= next_end or leaving is not None:  # blocks end: every swarm arrived, or t_max reached
            still = active if leaving is None else active & ~leaving
            for b in np.flatnonzero(alive).tolist():
                a, e = int(offsets[b]), int(offsets[b + 1])
                if k >= ends[b] or not still[a:e].any():
                    alive[b] = False
                    steps_done[b] = k
                    if leaving is None:
                        leaving = np.zeros(n_tot, dtype=np.bool_)
                    leaving[a:e] = True
            next_end = int(ends[alive].min()) if alive.any() else k + 1
        if leaving is not None and alive.any():
            pos_all[rows], vel_all[rows] = pos, vel
            latched_full[sel] = latched
            left_at[leaving & active] = k
            active &= ~leaving
            rows, sel, where, cur, g_rows, inverse, pi = compact()
            pj = where[pair_j[sel]]
            latched = latched_full[sel]
            focal = np.arange(len(rows), dtype=np.int64)
            pos, vel = cur.pos, cur.vel
            whole = False
    _nan_after_leaving(positions, velocities, left_at, np.repeat(steps_done, sizes))
    out = _trajectories(blocks, offsets, steps_done, positions, velocities, arrival)
    if stats is not None:
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        stats.add(BatchStats(calls, agent_steps, wall, n_tot, cpu, 1))
    return out


def _samples(steps: int, rows: int) -> F64:
    """An uninitialised (steps, rows, 3) array of samples: its memory is touched only where written."""
    return np.empty((steps, rows, 3))


def _nan_after_leaving(positions: F64, velocities: F64, left_at: I64, last: I64) -> None:
    """NaN in each row's samples after the step it left at (its swarm arrived) up to the last step
    of its block, which `simulate` writes as NaN; the samples before were all written."""
    for row in np.flatnonzero(left_at < last).tolist():
        positions[left_at[row] + 1 : last[row] + 1, row] = np.nan
        velocities[left_at[row] + 1 : last[row] + 1, row] = np.nan


def _run_comm_stack(blocks: Sequence[tuple[Scenario, Params]], stats: BatchStats | None) -> list[Trajectory]:
    """Fly blocks that share a `stack_key` with imperfect links as one stack (the module docstring):
    the steps of `zenswarm.engine.Engine` under views, on every block's UAVs at once."""
    t0, c0 = time.perf_counter(), time.process_time()
    p = blocks[0][1]
    dt = p.dt
    scenarios = [sc for sc, _ in blocks]
    fleets = [sc.fleet() for sc in scenarios]
    sizes = np.array([len(f.pos) for f in fleets], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    swarm_shift = np.concatenate([[0], np.cumsum([len(sc.labels) for sc in scenarios])]).astype(np.int64)
    n_tot = int(offsets[-1])
    scene_of = np.repeat(np.arange(len(blocks)), sizes)
    swarm = np.concatenate([f.swarm + swarm_shift[b] for b, f in enumerate(fleets)]).astype(np.int64)
    goal = np.concatenate([f.goal for f in fleets])
    fixed_wing = np.concatenate([f.fixed_wing for f in fleets])
    gains = _gains([q for _, q in blocks], sizes)
    ends = np.array([steps_of(sc.params.t_max, dt) for sc in scenarios], dtype=np.int64)
    total = int(ends.max()) if len(blocks) else 0
    pos = np.concatenate([f.pos for f in fleets])
    vel = np.concatenate([f.vel for f in fleets])
    positions = np.full((total + 1, n_tot, 3), np.nan)
    velocities = np.full((total + 1, n_tot, 3), np.nan)
    positions[0], velocities[0] = pos, vel
    alive = ends > 0
    active = np.repeat(alive, sizes)
    steps_done = np.zeros(len(blocks), dtype=np.int64)
    arrival: list[dict[str, float | None]] = [dict.fromkeys(sc.labels) for sc in scenarios]
    views = CommViews(scenarios[0].comm, [sc.comm_seed for sc in scenarios], dt, sizes.tolist())
    views.exchange(0, pos, vel, active)
    view = views.blocks(0, pos, vel, active)
    latch_keys = np.empty(0, dtype=np.int64)
    k = calls = agent_steps = 0
    while active.any():
        uav = view.uav
        fleet = Fleet(view.pos, view.vel, swarm[uav], goal[uav], fixed_wing[uav], view.age)
        pi, pj = view.pairs()
        keys = uav[pi] * n_tot + uav[pj]
        latched = np.zeros(len(keys), dtype=np.bool_)
        if len(latch_keys) and len(keys):  # the engine's `_latched_of`: keys are sorted
            at = np.minimum(np.searchsorted(keys, latch_keys), len(keys) - 1)
            latched[at[keys[at] == latch_keys]] = True
        row_gains = Gains(w=gains.w[:, uav], k=gains.k[uav], rule={n: v[uav] for n, v in gains.rule.items()})
        d = decide(fleet, view.own_row, pi, pj, latched, p, row_gains)
        latch_keys = keys[d.latched]
        g = view.receiver
        vel[g] = d.vel
        pos[g] = view.pos[view.own_row] + d.vel * dt
        k += 1
        calls += 1
        agent_steps += len(g)
        positions[k, g], velocities[k, g] = pos[g], vel[g]
        views.exchange(k, pos, vel, active)
        view = views.blocks(k, pos, vel, active)
        leaving, peer = arrivals(view, swarm, goal, p.goal_radius)
        views.forgotten[view.link[peer]] = True
        gone = view.receiver[leaving]
        for code in np.unique(swarm[gone]).tolist():
            b = int(scene_of[gone[swarm[gone] == code][0]])
            label = scenarios[b].labels[code - int(swarm_shift[b])]
            if arrival[b][label] is None:
                arrival[b][label] = k * dt
        active[gone] = False
        flying = np.bincount(scene_of, weights=active, minlength=len(blocks))
        ended = alive & ((ends <= k) | (flying == 0))  # blocks end: t_max reached, or every swarm arrived
        steps_done[ended] = k
        alive &= ~ended
        active &= alive[scene_of]
        if leaving.any() or peer.any() or ended.any():
            view = view.subset(~peer, active[view.receiver])
    out = _trajectories(blocks, offsets, steps_done, positions, velocities, arrival)
    if stats is not None:
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        stats.add(BatchStats(calls, agent_steps, wall, n_tot, cpu, 1))
    return out


def _trajectories(
    blocks: Sequence[tuple[Scenario, Params]],
    offsets: I64,
    steps_done: I64,
    positions: F64,
    velocities: F64,
    arrival: Sequence[dict[str, float | None]],
) -> list[Trajectory]:
    """One `Trajectory` per block of a stack: views of the stack's arrays (disjoint per block)."""
    out = []
    for b, (sc, q) in enumerate(blocks):
        a, e, n_s = int(offsets[b]), int(offsets[b + 1]), int(steps_done[b])
        out.append(
            Trajectory.of(
                sc,
                engine="numpy-batch",
                params=msgspec.structs.replace(q, t_max=sc.params.t_max),
                position=positions[: n_s + 1, a:e],
                velocity=velocities[: n_s + 1, a:e],
                arrival_time=arrival[b],
            )
        )
    return out


def block_sizes(blocks: Sequence[tuple[Scenario, Params]]) -> F64:
    """Work estimate per block: UAVs × steps (for balancing blocks over processes)."""
    return np.array([len(sc.uavs) * sc.params.max_steps for sc, _ in blocks], dtype=float)
