"""Per-UAV series over time, derived from a `Trajectory`: what the time-series figure draws and
what the exports carry besides the states.

Each series is (T, N) in canonical UAV order, NaN where a UAV has no state (not yet recorded, or
its swarm has left):

* `speed` |v| [m/s]; `pitch` the flight-path angle atan2(v_z, |v_xy|) [rad];
* `turn_rate` the angle between the velocity of sample k−1 and k over their time step [rad/s]
  (NaN at the first sample of a UAV);
* `min_inter` / `min_intra` the distance to the nearest UAV of another / of the same swarm [m]
  (NaN when there is none);
* `avoidance` whether the avoidance rule saw a threat (|O_i| > 0) in the decision that led to
  sample k, found by replaying `zenswarm.model.decide` on the recorded states of sample k−1 with
  the run's parameters and the latches of the replay's previous step. Under perfect links that is
  the decision the run made; under a communication model the UAVs decided from delayed or noisy
  views, and the replay (true states) is an approximation.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from zenswarm.analysis.metrics import pitch_angle, speed, turn_angle
from zenswarm.engine import candidate_pairs
from zenswarm.model import F64, I64, Decision, Fleet, decide
from zenswarm.trajectory import Trajectory

Bool = np.ndarray[Any, np.dtype[np.bool_]]


@dataclass(frozen=True, slots=True)
class Series:
    t: F64  # (T,) s
    speed: F64  # (T, N) m/s
    turn_rate: F64  # (T, N) rad/s
    pitch: F64  # (T, N) rad
    min_inter: F64  # (T, N) m
    min_intra: F64  # (T, N) m
    avoidance: Bool  # (T, N)
    present: Bool  # (T, N) the UAV has a state at the sample


def nearest(position: F64, swarm: list[str]) -> tuple[F64, F64]:
    """(T, N) distance to the nearest other-swarm and same-swarm UAV [m], NaN where none."""
    n_t, n = position.shape[:2]
    codes = np.unique(np.array(swarm), return_inverse=True)[1]
    same = codes[:, None] == codes[None, :]
    inter = np.full((n_t, n), np.nan)
    intra = np.full((n_t, n), np.nan)
    eye = np.eye(n, dtype=np.bool_)
    per = max(1, 2_000_000 // max(1, n * n))
    for a in range(0, n_t, per):
        p = position[a : a + per]
        d = speed(p[:, :, None, :] - p[:, None, :, :])
        d = np.where(np.isfinite(d), d, np.inf)
        for mask, out in ((~same, inter), (same & ~eye, intra)):
            m = np.where(mask, d, np.inf).min(axis=2)
            out[a : a + per] = np.where(np.isfinite(m), m, np.nan)
    return inter, intra


def replay(traj: Trajectory) -> Iterator[tuple[int, I64, Decision]]:
    """(k, UAVs present at sample k, the decision `zenswarm.model.decide` makes from sample k) for
    every sample but the last, with the CPA latches carried from step to step as the engine does.
    Under perfect links the decisions' velocities are the run's velocities of sample k + 1."""
    pos, vel = traj.position, traj.velocity
    n_t, n = pos.shape[:2]
    labels = sorted(set(traj.swarm))
    codes = np.array([labels.index(s) for s in traj.swarm], dtype=np.int64)
    fixed_wing = np.array([u == "fixed_wing" for u in traj.uav_type], dtype=np.bool_)
    latched_keys = np.empty(0, dtype=np.int64)
    for k in range(n_t - 1):
        g = np.flatnonzero(np.isfinite(pos[k, :, 0]) & np.isfinite(vel[k, :, 0]))
        if len(g) == 0:
            latched_keys = latched_keys[:0]
            continue
        fleet = Fleet(pos[k, g], vel[k, g], codes[g], traj.target[g], fixed_wing[g])
        focal = np.arange(len(g), dtype=np.int64)
        pi, pj = candidate_pairs(fleet.pos, traj.params)  # as the engine: dense, or a KD-tree above 64
        keys = g[pi] * n + g[pj]
        d = decide(fleet, focal, pi, pj, np.isin(keys, latched_keys), traj.params)
        latched_keys = keys[d.latched]
        yield k, g, d


def avoidance_active(traj: Trajectory) -> Bool:
    """(T, N): the rule saw a threat in the decision that led to each sample (see the module)."""
    out = np.zeros(traj.position.shape[:2], dtype=np.bool_)
    for k, g, d in replay(traj):
        out[k + 1, g] = d.threats > 0
    return out


def series(traj: Trajectory) -> Series:
    """Every per-UAV series of `traj` (see the module docstring)."""
    pos, vel = traj.position, traj.velocity
    present = np.isfinite(pos[:, :, 0]) & np.isfinite(vel[:, :, 0])
    spd = np.where(present, speed(vel), np.nan)
    turn = np.full(spd.shape, np.nan)
    if len(traj.t) > 1:
        angle, _axis = turn_angle(vel[:-1], vel[1:])
        dt = np.diff(traj.t)[:, None]
        turn[1:] = np.where(present[:-1] & present[1:], angle / dt, np.nan)
    inter, intra = nearest(pos, traj.swarm)
    return Series(
        t=traj.t,
        speed=spd,
        turn_rate=turn,
        pitch=np.where(present, pitch_angle(vel), np.nan),
        min_inter=inter,
        min_intra=intra,
        avoidance=avoidance_active(traj),
        present=present,
    )
