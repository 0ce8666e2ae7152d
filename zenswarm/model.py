"""The flight model of docs/spec/model.md §1-3, as pure functions: numpy in, numpy out.

Frame: right-handed, metres, z up; velocities in m/s; time in s. Nothing here does I/O, reads a clock
or knows about processes. Both runtimes call `decide`:

* the in-process engine with every active UAV as focal and all candidate pairs at once;
* a UAV process with itself as the only focal UAV and its peers' broadcast states.

**Bit-equality across runtimes.** A `Fleet` lists UAVs in canonical order (`canonical_order`). Pair
terms are computed elementwise (IEEE-exact arithmetic only: + − × ÷ √, no SIMD-variant
transcendental functions on the default path) and summed per focal UAV with `np.bincount`, which
accumulates sequentially in pair order. Pairs are ordered by focal, then neighbour, in canonical
order, so a UAV's sums see the same addends in the same order whatever else is in the batch.

The parts: vector arithmetic (`zenswarm.vectors`), the distance laws (`zenswarm.laws`), the
flight constraints (`zenswarm.constraints`), arrival (`zenswarm.arrival`) and the inter-swarm
avoidance rules, plug-ins behind one interface (`zenswarm.avoidance`). This module holds the
flocking terms and puts the parts together.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from zenswarm.avoidance import Encounter
from zenswarm.constraints import constrain_cols
from zenswarm.laws import braking_curve, psi
from zenswarm.params import Params
from zenswarm.vectors import F64, I64, Bool, mean_per_focal, norm, unit

__all__ = ["F64", "I64", "Bool"]  # the array aliases are the model's vocabulary too


def canonical_order(ids: list[str]) -> list[int]:
    """Indices that sort UAV ids naturally ('uav2' < 'uav10'): the neighbour order of both runtimes."""
    return sorted(range(len(ids)), key=lambda n: natural_key(ids[n]))


def natural_key(uav_id: str) -> tuple[tuple[int, int | str], ...]:
    """The sort key of `canonical_order`: digit runs compare as numbers."""
    return tuple((0, int(tok)) if tok.isdigit() else (1, tok) for tok in re.findall(r"\d+|\D+", uav_id))


@dataclass(frozen=True, slots=True)
class Fleet:
    """States of the UAVs one decision sees, in canonical order (N rows).

    `swarm` holds integer codes whose order is the order of the swarm labels (the overtaking
    tie-break compares labels); `fixed_wing` is True for fixed-wing, False for quadrotor UAVs.
    `age` is how old each row's state is [s]: a·dt for a peer state a ticks old under the
    communication model (`zenswarm.comm`; its position already predicted to the decision's tick),
    0 for the deciding UAV's own row; None means 0 everywhere (perfect links).
    """

    pos: F64  # (N, 3) m
    vel: F64  # (N, 3) m/s
    swarm: I64  # (N,)
    goal: F64  # (N, 3) m, the swarm's end point
    fixed_wing: Bool  # (N,)
    age: F64 | None = None  # (N,) s


@dataclass(frozen=True, slots=True)
class Decision:
    """New velocities of the focal UAVs and the updated CPA latches of the pairs."""

    vel: F64  # (M, 3) m/s, rows in the order of `focal`
    latched: Bool  # (P,), per candidate pair
    threats: I64  # (M,), number of CPA threats |O_i| per focal UAV (diagnostic)


@dataclass(frozen=True, slots=True)
class Gains:
    """Per-UAV weights and gains, for batches whose rows fly different parameter sets (optimiser).

    Each array has one entry per fleet row; where given, it replaces the scalar of `Params`
    (`w`: rows w1..w4, shape (4, N); `k`: (N,)); `rule` holds, per row, the avoidance rule's
    `row_gains` (the paper rule: `k_cpa`). Multiplying by an array entry is the same IEEE
    operation as by the scalar, so a row's result equals a run with those `Params`.
    """

    w: F64  # (4, N)
    k: F64  # (N,)
    rule: Mapping[str, F64] = field(default_factory=dict)  # each (N,)


@dataclass(frozen=True, slots=True)
class Forces:
    """The force terms of the focal UAVs (docs/spec/model.md §2-3) before combination.

    Vectors are (M, 3) rows from `forces`, component-major (3, M) inside this module.
    """

    sep: F64  # repulsion f_sep (intra-swarm and safety net) [m/s]
    cpa: F64  # the avoidance rule's force (the paper's f_cpa) [m/s]
    ali: F64  # alignment f_ali [m/s]
    cen: F64  # cohesion f_cen [m]
    tar: F64  # target f_tar (unit, or raw [m]); a direction-choosing rule's choice
    latched: Bool  # (P,), the rule's latches after this step
    threats: I64  # (M,), |O_i|

    def transposed(self) -> Forces:
        """The same terms with each vector field transposed ((M, 3) ⇄ (3, M))."""

        def t(x: F64) -> F64:
            return np.ascontiguousarray(x.T)

        return Forces(
            t(self.sep), t(self.cpa), t(self.ali), t(self.cen), t(self.tar), self.latched, self.threats
        )


def dense_pairs(n: int, focal: I64) -> tuple[I64, I64]:
    """All ordered candidate pairs (i, j), i in `focal`, j ≠ i, sorted by (i, j)."""
    j = np.arange(n, dtype=np.int64)
    ii = np.repeat(focal, n)
    jj = np.tile(j, len(focal))
    keep = ii != jj
    return ii[keep], jj[keep]


# Internally vectors are stored component-major, (3, K): row c is component c of K vectors. Rows are
# then contiguous and per-vector scalars (K,) broadcast without reshaping.


def decide(
    fleet: Fleet,
    focal: I64,
    pair_i: I64,
    pair_j: I64,
    latched: Bool,
    p: Params,
    gains: Gains | None = None,
) -> Decision:
    """One synchronous decision step (docs/spec/model.md §3.7) for the `focal` UAVs of `fleet`.

    `pair_i`/`pair_j` index `fleet`; they must cover every pair within range of each focal UAV
    (a superset is fine: out-of-range pairs are filtered here) and be sorted by (i, j).
    `latched[k]` is the avoidance latch of pair k from the previous step. Reads the state at n−1
    only. `gains` optionally gives per-UAV weights and gains (a batch of different parameter sets).
    """
    own_vel, f = _forces(fleet, focal, pair_i, pair_j, latched, p, gains)
    v_des = _combine(own_vel, f, p, None if gains is None else gains.w.take(focal, axis=1))
    new_vel = constrain_cols(own_vel, v_des, fleet.fixed_wing[focal], p)
    return Decision(
        vel=np.ascontiguousarray(new_vel.T), latched=f.latched, threats=f.threats.astype(np.int64, copy=False)
    )


def forces(
    fleet: Fleet,
    focal: I64,
    pair_i: I64,
    pair_j: I64,
    latched: Bool,
    p: Params,
    gains: Gains | None = None,
) -> Forces:
    """The force terms of `decide` (same arguments), uncombined and unconstrained, as (M, 3) rows."""
    return _forces(fleet, focal, pair_i, pair_j, latched, p, gains)[1].transposed()


def combine(own_vel: F64, f: Forces, p: Params, weights: F64 | None = None) -> F64:
    """Desired velocities v_des (M, 3) of eq 15 / Algorithm 1 from `forces`' rows; `weights` (4, M)
    replace w1..w4."""
    v_des = _combine(np.asarray(own_vel, dtype=np.float64).T, f.transposed(), p, weights)
    return np.ascontiguousarray(v_des.T)


def _combine(own_vel: F64, f: Forces, p: Params, weights: F64 | None) -> F64:
    """eq 15 / Algorithm 1 on (3, M) arrays: additive, or exclusive while a threat exists."""
    w1, w2, w3, w4 = (p.w1, p.w2, p.w3, p.w4) if weights is None else tuple(weights)
    repulsion = f.sep + f.cpa
    v_des: F64 = w1 * repulsion + w2 * f.ali + w3 * f.cen + w4 * f.tar
    if p.combine == "exclusive":
        # while in conflict, only repulsion and what the rule keeps: the own velocity or the target
        keeps_velocity = p.rule.conflict_keeps == "velocity"
        conflict = own_vel + w1 * repulsion if keeps_velocity else w1 * repulsion + w4 * f.tar
        v_des = np.where(f.threats > 0, conflict, v_des)
    return v_des


def _forces(
    fleet: Fleet, focal: I64, pair_i: I64, pair_j: I64, latched: Bool, p: Params, gains: Gains | None
) -> tuple[F64, Forces]:
    """Own velocities (3, M) and the force terms (component-major) with the new latches and threats.

    Each pair term is evaluated only on the pairs of the set it is summed over (a subset keeps the
    pair order, so the sums are the same).
    """
    n = len(fleet.pos)
    state = np.concatenate((fleet.vel.T, fleet.pos.T))  # (6, N): velocity, position
    diff = state.take(pair_j, axis=1) - state.take(pair_i, axis=1)  # (6, P): v_ij = v_j − v_i, p_ij
    rel = diff[3:]
    sq = diff * diff
    vv = sq[0] + sq[1] + sq[2]  # |v_ij|²
    r = np.sqrt(sq[3] + sq[4] + sq[5])  # |p_ij|
    swarm = fleet.swarm
    same = swarm[pair_j] == swarm[pair_i]
    in_s = same & (r < p.D_safe1)  # S_i
    repulse = in_s & (r < p.d_sep)  # R_i; the safety net E_i is added below
    other = (~same & (r < p.D_safe2)).nonzero()[0]  # the pairs the avoidance rule looks at

    # target (eq 12): the unit direction is also the preferred direction of the 'vo' rule
    own = state.take(focal, axis=1)
    own_vel = own[:3]
    to_goal = fleet.goal.take(focal, axis=0).T - own[3:]
    goal_dir = unit(to_goal)
    f_tar = goal_dir if p.target_mode == "unit" else to_goal

    # inter-swarm avoidance: the rule's force joins the repulsion, its direction replaces the target's
    encounter = Encounter(
        pos=state[3:],
        vel=state[:3],
        swarm=swarm,
        fixed_wing=fleet.fixed_wing,
        focal=focal,
        goal_dir=goal_dir,
        pair_i=pair_i,
        pair_j=pair_j,
        diff=diff,
        vv=vv,
        r=r,
        other=other,
        latched=latched,
        gains=None if gains is None else gains.rule,
        age=fleet.age,
        to_goal=to_goal,
    )
    avoided = p.rule.decide(encounter, p.avoidance, p)
    if avoided.direction is not None:
        f_tar = avoided.direction if p.target_mode == "unit" else avoided.direction * norm(to_goal)
    if p.inter_sep_net and avoided.net is not None and len(avoided.net):
        repulse[avoided.net] = True
    f_cpa = np.zeros((3, len(focal))) if avoided.force is None else avoided.force

    # repulsion (eq 5-6), mean over the interacting neighbours R_i
    rep = repulse.nonzero()[0]
    if len(rep):
        r_r = r[rep]
        away = -rel.take(rep, axis=1) / np.maximum(r_r, p.r_min)
        rep_i = pair_i[rep]
        k_sep = p.k if gains is None else gains.k.take(rep_i)
        f_sep, _ = mean_per_focal(rep_i, (k_sep * psi(r_r, p.d_sep, p.r_min)) * away, n)
    else:  # what the mean over no neighbours gives (0 / 1), without a dozen calls on empty arrays
        f_sep = np.zeros((3, n))

    # alignment (eq 7-10) and cohesion (eq 11) over S_i: one mean of the rows (a_ij, p_ij)
    s = in_s.nonzero()[0]
    terms = diff.take(s, axis=1)  # (v_ij, p_ij); the v_ij rows become a_ij
    if p.alignment_mode == "friction":
        a_ij = terms[:3]  # v_ij, scaled in place by the friction gain below
        speed_rel = np.sqrt(vv[s])
        v_allowed = np.maximum(p.v_tor, braking_curve(r[s] - p.r0_tor, p.a_tor, p.k_tor))
        excess = speed_rel - v_allowed
        gain = np.where(excess > 0.0, p.C_tor * excess / np.where(speed_rel > 0, speed_rel, 1.0), 0.0)
        a_ij *= gain
    flock, _ = mean_per_focal(pair_i[s], terms, n)

    flock = flock.take(focal, axis=1)
    return own_vel, Forces(
        sep=f_sep.take(focal, axis=1),
        cpa=f_cpa,
        ali=flock[:3],
        cen=flock[3:],
        tar=f_tar,
        latched=avoided.latched,
        threats=avoided.threats,
    )
