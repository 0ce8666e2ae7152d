"""Turn-aware joint velocity selection (`avoidance = "vo"`, the default), safe in dense encounters.

Frame and units as in `zenswarm.model`: metres, seconds, m/s, z up; arrays are component-major
(3, K). The rule only chooses the *direction* that replaces the target term f_tar; the intra-swarm
terms, the safety net and `constrain` are the model's, unchanged. Per focal UAV i:

0. Aim (`aim = "swarm"`, the default): ĝ_i = unit(g − c_i), i.e. i steers for the end point g
   plus its offset p_i − c_i from the centroid c_i of itself and its flocking neighbours S_i. The
   members then fly parallel instead of converging on g, so the swarm keeps its spacing up to
   arrival (acceptance A2; docs/avoidance-study/intra-swarm.md). `aim = "own"`: ĝ_i =
   unit(g − p_i), the model's target direction.
1. Preferred velocity u_pref = v0·ĝ_i.
2. Candidates u_c = v0·(A_c ĥ + B_c ĥ⊥ + G_c e_z): ĥ the horizontal heading of ĝ_i, ĥ⊥ = e_z × ĥ
   (port), A_c = cos γ cos δ, B_c = cos γ sin δ, G_c = sin γ for yaw offsets δ ∈ {0, ±Δψ, …,
   ±n_ψ Δψ} and flight-path angles γ ∈ {0, ±Δγ, …, ±n_γ Δγ} (clipped to the pitch limits); plus u_pref
   itself (index 0) and the current direction v0·v̂_i (index 1). The cos/sin are Python `math`
   constants, so every per-pair operation is + − × ÷ √ only.
3. Turn-aware miss: i reaches u after T(u) = acos~(v̂_i·û)/ω_max (ω_max = θ_max/dt; quadrotors:
   max(that, |u − v_i|/a_max)), flying the chord (v_i + u)/2 meanwhile, then u; j flies straight
   at v_j. μ_ij(u) = min over t ∈ [0, τ_h] of |p_j(t) − p_i(t)|, closed form on both segments.
   acos~ is Abramowitz & Stegun 4.4.45 (|error| ≤ 7e-5 rad; a polynomial and one √).
4. Latch (threat set O_i): pair (i, j) of different swarms within D_safe2 is latched when
   μ_ij(u_pref) < d0 + b (b = b_on, or b_off if it was latched). Without a latched pair i
   keeps u_pref, i.e. the ordinary target term.
5. Joint choice for a latched UAV over every other-swarm UAV within D_safe2:
   μ_i(u) = min_j μ_ij(u),
   J(u) = w_dev (1 − û·ĝ) + w_smooth (1 − û·v̂_i) + w_port max(0, δ) + w_pitch γ²
          + [μ_i(u) < d0 + b_on] (w_unsafe + k_unsafe (d0 + b_on − μ_i(u))),
   u* = argmin J (the first candidate on ties). û* replaces f_tar.

6. Stale states. A peer state of age a > 0 (`Encounter.age`: delayed, or held over lost messages;
   its position already predicted to now at constant velocity) widens that pair's protected
   distance by e_j = k_age·drift_j(a) + k_noise·σ. drift_j bounds how far the peer can have left the
   predicted straight line since: a fixed-wing peer at speed v turning at ω_max by at most
   R(1 − cos ω_max a) ≤ v·ω_max·a²/2, a quadrotor accelerating at a_max by a_max·a²/2. σ is the
   assumed position noise (a parameter: one decision cannot tell noise from motion). The latch
   test becomes μ_ij(u_pref) < d0 + b + e_j, and the joint miss min_j (μ_ij(u) − e_j). A fresh
   state (a = 0: always the own one, every one under perfect links) gets e_j = 0, so the rule is
   then exactly the rule without ages. A state older than `max_age` is left out of steps 4-5 (the
   safety net still sees it): its allowance, which grows as a², would make every candidate unsafe
   and, in the joint minimum, let that one pair alone decide the choice. Such states are not
   rare: a range-only link (prediction "none", no timeout) holds a peer that left range where it
   was, for ever, and the UAV may later fly to within D_safe2 of that ghost.

7. Hull (`hull` > 0). A swarm that another swarm's UAV passes is squeezed when only its nearest
   members swerve: they turn into their mates (acceptance A2; docs/avoidance-study/intra-swarm.md).
   With a hull, focal i also checks, for each other-swarm pair (i, j), the pairs (m, j) of its
   mates m within `hull` (same swarm, in pair order) as if each flew i's candidate from its own
   place: relative position (p_j − p_i) − (p_m − p_i), i's velocity and turn. The latch test and the
   joint miss take the minimum over those pairs too, so the members near a threat swerve together,
   as one body, instead of into each other. Every operation is one of the steps above on more
   pairs, so the runtimes stay bit-equal.

8. Mate guard (`k_mate` > 0; on by default, k_mate = 1.5 with mate_free). The passing squeeze of step 7
   again: a latched UAV's candidate that closes one of its mates m (same swarm, within
   `mate_radius`) costs k_mate per metre by which the turn-aware miss of the pair (i, m) over
   `mate_horizon`, m flying straight at v_m, falls below min(d0 + `mate_margin`, |p_m − p_i|):
   J(u) += k_mate · max_m max(0, min(d0 + margin, r_im) − μ_im(u)). Below the other-swarm terms
   (w_unsafe, k_unsafe), above the deviation terms: the UAV still keeps its other-swarm miss, but it
   picks, among the safe candidates, one that does not swerve into its mates. With `mate_free`, a
   UAV without an other-swarm threat whose preferred velocity closes a mate that way chooses a
   candidate too (the same cost, over its other-swarm pairs in range as in step 5). k_mate = 1.5
   with mate_free holds A2 on the 250-scene battery, perfect and imperfect links
   (docs/avoidance-study/intra-swarm.md §5, §7); k_mate = 0 turns it off (the rule before).

9. Boost (`k_boost` > 0; off by default, NumPy reference only): while another swarm's UAV is within
   `boost_trigger`, an extra intra-swarm repulsion k_boost·ψ(r; boost_reach)·(p_i − p_m)/r, averaged
   over the mates within boost_reach in pair order, joins the model's repulsion (`Avoidance.force`).

What it needs from the broadcasts: p_j, v_j and the swarm label of each peer (as the paper rule),
and, from the receive path, how old each held state is.

**Bit-equality.** Per-pair terms are elementwise; the per-focal minimum over pairs is
`np.minimum.reduceat` over the focal's contiguous block of pairs (min is exact, so any order gives
the same value), and the argmin over candidates runs in the fixed candidate order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from functools import lru_cache
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, ClassVar, Final, Literal, cast

import msgspec
import numpy as np

from zenswarm.avoidance import Avoidance, AvoidanceParams, Encounter, no_threats
from zenswarm.bounds import Bound, NonNegative
from zenswarm.laws import psi
from zenswarm.vectors import EPS, F64, I64, Bool, dot, mean_per_focal, unit

if TYPE_CHECKING:
    from zenswarm.params import Params

_N_EXTRA: Final = 2  # candidates 0 (u_pref) and 1 (current direction) precede the grid


class VoParams(AvoidanceParams, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Parameters of the turn-aware joint velocity selection (see the module docstring)."""

    rule: str = "vo"
    aim: Literal["own", "swarm"] = "swarm"
    """What a UAV steers for (module docstring, step 0): "own", its swarm's end point; "swarm", the
    end point plus its offset from its swarm's centroid, so the members fly parallel to arrival."""
    hull: NonNegative = 0.0
    """Radius of the own-swarm neighbourhood that a UAV's choice also protects [m] (module docstring,
    step 7): its mates within it are checked as if they flew the UAV's candidate; 0 turns it off."""
    b_on: NonNegative = 5.0
    """Buffer over d0 of the planned miss; a pair latches below d0 + b_on [m]."""
    b_off: NonNegative = 8.0
    """Buffer over d0 that keeps a latched pair latched (hysteresis) [m]."""
    yaw_step: Annotated[float, msgspec.Meta(gt=0, le=math.pi)] = math.radians(15.0)
    """Yaw spacing Δψ of the candidate grid [rad]."""
    yaw_count: Annotated[int, msgspec.Meta(ge=0, le=24)] = 8
    """Candidate yaw offsets per side, δ ∈ {0, ±Δψ, …, ±count·Δψ}."""
    pitch_step: Annotated[float, msgspec.Meta(gt=0, lt=math.pi / 2)] = 0.25
    """Flight-path-angle spacing Δγ of the grid [rad] (clipped to the pitch limits)."""
    pitch_count: Annotated[int, msgspec.Meta(ge=0, le=6)] = 2
    """Candidate flight-path angles per side, γ ∈ {0, ±Δγ, …, ±count·Δγ}."""
    w_dev: NonNegative = 2.0
    """Cost weight of 1 − cos(angle to the target direction)."""
    w_smooth: NonNegative = 0.6
    """Cost weight of 1 − cos(turn from the current velocity)."""
    w_port: NonNegative = 0.2
    """Cost per rad of yaw offset to port (right-of-way: prefer starboard) [1/rad]."""
    w_pitch: NonNegative = 0.5
    """Cost per rad² of flight-path angle [1/rad²]."""
    w_unsafe: NonNegative = 1000.0
    """Cost of a candidate whose joint miss is below d0 + b_on."""
    k_unsafe: NonNegative = 100.0
    """Extra cost per metre of that shortfall [1/m]."""
    k_age: NonNegative = 1.0
    """Scale of the drift allowance of a peer state of age a > 0 (module docstring, step 6): k_age ·
    v_j·ω_max·a²/2 for a fixed-wing peer, k_age · a_max·a²/2 for a quadrotor [m]; 0 turns it off."""
    sigma: NonNegative = 1.0
    """Assumed standard deviation of the position noise of a received peer state, per component
    [m] (the rule cannot see the link's noise; a GNSS-grade 1 m by default)."""
    k_noise: NonNegative = 2.0
    """Noise allowance k_noise·sigma [m] added to the protected distance of a peer state of age
    a > 0 (a state that came over a link); 0 turns it off."""
    max_age: Annotated[float, msgspec.Meta(gt=0)] = 5.0
    """Age [s] beyond which a held peer state is not the rule's (module docstring, step 6): its pair
    is neither latched nor in the joint miss; inf keeps every state. A state that old cannot place
    the peer (its allowance grows as a²), and a range-only link holds a peer that left range where
    it was, for ever: such a ghost made every candidate unsafe and alone decided the choice."""
    k_mate: NonNegative = 1.5
    """Cost per metre by which a candidate closes a mate (same swarm, within `mate_radius`) below
    min(d0 + mate_margin, its distance now) within `mate_horizon`, the mate flying straight
    (module docstring, step 8) [1/m]; 0 turns it off."""
    mate_radius: NonNegative = 40.0
    """Radius of the mates the candidate choice protects (step 8) [m]."""
    mate_horizon: Annotated[float, msgspec.Meta(gt=0)] = 5.0
    """Horizon of the mate miss (step 8) [s]."""
    mate_margin: NonNegative = 2.0
    """Buffer over d0 of the mate miss (step 8) [m]."""
    mate_free: bool = True
    """Whether a UAV without an other-swarm threat also chooses a candidate when its preferred
    velocity closes a mate below min(d0 + mate_margin, its distance now) (step 8)."""
    k_boost: NonNegative = 0.0
    """Gain of an extra intra-swarm repulsion, k_boost·ψ(r; boost_reach) averaged over the mates
    within boost_reach, while another swarm's UAV is within boost_trigger (step 9); 0 turns it off."""
    boost_reach: Annotated[float, msgspec.Meta(gt=0)] = 30.0
    """Reach of the extra intra-swarm repulsion (step 9) [m]."""
    boost_trigger: NonNegative = 60.0
    """Distance of another swarm's UAV that switches the extra repulsion on (step 9) [m]."""

    docs: ClassVar[Mapping[str, tuple[str, str]]] = MappingProxyType(
        {
            "aim": ("-", "steer for the swarm's end point (own) or that plus the member's offset (swarm)"),
            "hull": ("m", "radius of the mates a UAV's choice also protects, as flying its candidate; 0 off"),
            "b_on": ("m", "buffer over d0 of the planned miss; a pair latches below d0 + b_on"),
            "b_off": ("m", "buffer over d0 that keeps a latched pair latched (hysteresis)"),
            "yaw_step": ("rad", "yaw spacing of the candidate grid"),
            "yaw_count": ("-", "candidate yaw offsets per side"),
            "pitch_step": ("rad", "flight-path-angle spacing of the grid (clipped to the pitch limits)"),
            "pitch_count": ("-", "candidate flight-path angles per side"),
            "w_dev": ("-", "cost weight of 1 − cos(angle to the target direction)"),
            "w_smooth": ("-", "cost weight of 1 − cos(turn from the current velocity)"),
            "w_port": ("1/rad", "cost per rad of yaw offset to port (prefer starboard)"),
            "w_pitch": ("1/rad²", "cost per rad² of flight-path angle"),
            "w_unsafe": ("-", "cost of a candidate whose joint miss is below d0 + b_on"),
            "k_unsafe": ("1/m", "extra cost per metre of that shortfall"),
            "k_age": ("-", "scale of the drift allowance of a stale peer state; 0: off"),
            "sigma": ("m", "assumed standard deviation of a received peer position, per component"),
            "k_noise": ("-", "noise allowance k_noise·sigma for a peer state that came over a link; 0: off"),
            "max_age": ("s", "a held peer state older than this is left out of the rule; inf: never"),
            "k_mate": ("1/m", "cost per metre a candidate closes a mate below d0 + mate_margin; 0: off"),
            "mate_radius": ("m", "radius of the mates the candidate choice protects"),
            "mate_horizon": ("s", "horizon of the mate miss"),
            "mate_margin": ("m", "buffer over d0 of the mate miss"),
            "mate_free": ("-", "a UAV without threats also chooses a candidate when it closes a mate"),
            "k_boost": ("-", "gain of an extra intra-swarm repulsion near another swarm; 0: off"),
            "boost_reach": ("m", "reach of the extra intra-swarm repulsion"),
            "boost_trigger": ("m", "distance of another swarm's UAV that switches it on"),
        }
    )

    def __post_init__(self) -> None:
        if self.b_off < self.b_on:
            raise ValueError(f"b_off ({self.b_off}) must be >= b_on ({self.b_on}) for the hysteresis")

    @property
    def reach(self) -> float:
        """The hull's and the mate guard's radii [m] (mates farther than D_safe1 are read there)."""
        return max(self.hull, self.mate_radius if self.k_mate > 0.0 else 0.0)


class VoRule:
    """Turn-aware joint velocity selection: it replaces the target direction of UAVs in conflict."""

    name = "vo"
    params = VoParams
    row_gains: tuple[str, ...] = ()
    conflict_keeps: Literal["velocity", "target"] = "target"
    hysteresis = (("b_on", "b_off"),)
    bounds: Mapping[str, Bound] = MappingProxyType(
        {
            b.name: b
            for b in (
                Bound("k_age", 0.0, 3.0, "linear", "-", "scale of the stale-state drift allowance"),
                Bound("k_noise", 0.0, 4.0, "linear", "-", "noise allowance in standard deviations"),
            )
        }
    )

    def gains(self, q: VoParams, p: Params) -> dict[str, float]:
        return {}

    def decide(self, enc: Encounter, q: VoParams, p: Params) -> Avoidance:
        goal_dir = aim_direction(enc, q, p)
        other = enc.other
        if enc.age is not None and len(other):  # step 6: states older than max_age are left out
            other = other[enc.age.take(enc.pair_j.take(other)) <= q.max_age]
        if not len(other) and not (q.mate_free and q.k_mate > 0.0):
            in_o, threats = no_threats(enc)
            return Avoidance(latched=in_o, threats=threats, direction=goal_dir)
        direction, in_o, threats = select(
            enc.vel,
            enc.fixed_wing,
            goal_dir,
            enc.focal,
            enc.pair_i,
            enc.pair_j,
            other,
            enc.diff,
            enc.latched,
            q,
            p,
            enc.age,
            hull_mates(enc, q),
            guard_mates(enc, q),
        )
        # the safety net acts on every other-swarm pair inside d0
        net = enc.other[enc.r[enc.other] < p.d0]
        return Avoidance(latched=in_o, threats=threats, direction=direction, net=net, force=boost(enc, q, p))


@lru_cache(maxsize=16)
def candidate_grid(
    yaw_step: float, yaw_count: int, pitch_step: float, pitch_count: int, pitch_min: float, pitch_max: float
) -> tuple[F64, F64, F64, F64, F64]:
    """The grid's constants (A, B, G, δ, γ), each (C,): order by |δ|, starboard first, then |γ|.

    δ > 0 turns to port (counter-clockwise seen from above); γ is the flight-path angle [rad].
    """
    yaws = [0.0]
    for k in range(1, yaw_count + 1):
        yaws += [-k * yaw_step, k * yaw_step]
    pitches = [0.0]
    for k in range(1, pitch_count + 1):
        pitches += [-k * pitch_step, k * pitch_step]
    pitches = [min(max(g, pitch_min), pitch_max) for g in pitches]
    delta = [d for d in yaws for _ in pitches]
    gamma = [g for _ in yaws for g in pitches]
    a = [math.cos(g) * math.cos(d) for d, g in zip(delta, gamma, strict=True)]
    b = [math.cos(g) * math.sin(d) for d, g in zip(delta, gamma, strict=True)]
    c = [math.sin(g) for g in gamma]
    out = tuple(np.array(x, dtype=np.float64) for x in (a, b, c, delta, gamma))
    for x in out:
        x.flags.writeable = False
    return cast(tuple[F64, F64, F64, F64, F64], out)


def acos_approx(c: F64) -> F64:
    """arccos(c) [rad] for c ∈ [−1, 1] by A&S 4.4.45 (|error| ≤ 7e-5), with + − × √ only."""
    x = np.abs(c)
    poly = 1.5707288 + x * (-0.2121144 + x * (0.0742610 + x * -0.0187293))
    a = np.sqrt(np.maximum(1.0 - x, 0.0)) * poly
    return np.where(c < 0.0, math.pi - a, a)


def _seg_min2(pp: F64, pr: F64, rr: F64, t_end: F64) -> F64:
    """min over t ∈ [0, t_end] of |p + r t|², given p·p, p·r, r·r (elementwise, broadcast)."""
    t = np.where(rr > 1e-12, -pr / np.where(rr > 1e-12, rr, 1.0), 0.0)
    t = np.minimum(np.maximum(t, 0.0), t_end)
    out: F64 = pp + t * (2.0 * pr + t * rr)
    return out


def miss2(
    pp: F64,
    pw: F64,
    pb: F64,
    ww: F64,
    wb: F64,
    bb: F64,
    pu: F64,
    wu: F64,
    bu: F64,
    uu: F64 | float,
    turn: F64,
    horizon: float,
) -> F64:
    """Squared turn-aware miss μ² [m²] from dot products (elementwise, broadcast).

    p = p_j − p_i, b = v_j, w = v_j − v_i/2, u the candidate; i flies (v_i + u)/2 for `turn` s, then
    u, so the relative velocities are r1 = w − u/2 and r2 = b − u.
    """
    pr1 = pw - 0.5 * pu
    rr1 = ww - wu + 0.25 * uu
    d1 = _seg_min2(pp, pr1, rr1, turn)
    p1p1 = pp + turn * (2.0 * pr1 + turn * rr1)  # |p(T)|²
    r1r2 = wb - wu - 0.5 * bu + 0.5 * uu
    p1r2 = (pb - pu) + turn * r1r2
    rr2 = bb - 2.0 * bu + uu
    d2 = _seg_min2(p1p1, p1r2, rr2, horizon - turn)
    return np.maximum(np.minimum(d1, d2), 0.0)


def select(
    vel: F64,
    fixed_wing: Bool,
    goal_dir: F64,
    focal: I64,
    pair_i: I64,
    pair_j: I64,
    other: I64,
    diff: F64,
    latched: Bool,
    q: VoParams,
    p: Params,
    age: F64 | None = None,
    mates: I64 | None = None,
    guard: I64 | None = None,
) -> tuple[F64, Bool, I64]:
    """The rule for the `focal` UAVs: direction (3, M) unit, new latches (P,), threats (M,).

    `vel` (3, N) [m/s] are all fleet velocities, `goal_dir` (3, M) the focal unit target
    directions ĝ, `other` the indices of the other-swarm pairs within D_safe2 (sorted), `diff`
    (6, P) the pair rows (v_j − v_i, p_j − p_i) of the model, `latched` (P,) the previous latches,
    `age` (N,) [s] how old each fleet row's state is (None: all 0), `mates` the indices of the
    same-swarm pairs whose UAVs the focal choice also protects (step 7; None: none).
    """
    n, m = vel.shape[1], len(focal)
    in_o = np.zeros(len(latched), dtype=np.bool_)
    direction = goal_dir
    threats = np.zeros(m, dtype=np.int64)
    free = guard is not None and q.mate_free
    if not len(other) and not free:
        return direction, in_o, threats
    v0 = p.v0
    omega = p.theta_max / p.dt
    horizon = p.tau_h
    slot = np.full(n, -1, dtype=np.int64)
    slot[focal] = np.arange(m, dtype=np.int64)

    # per focal: own velocity, its speed and unit, the preferred velocity
    vi = vel.take(focal, axis=1)
    vi_n = np.sqrt(dot(vi, vi))
    moving = vi_n > EPS
    vi_hat = vi / np.where(moving, vi_n, 1.0)
    u_pref = v0 * goal_dir

    def turn_time(cos_turn: F64, vu: F64, fw: Bool, speed2: F64) -> F64:
        """Time [s] to reach u: turn at ω_max (and, for quadrotors, accelerate at a_max)."""
        t = acos_approx(np.minimum(np.maximum(cos_turn, -1.0), 1.0)) / omega
        dv = np.sqrt(np.maximum(speed2 - 2.0 * vu + v0 * v0, 0.0))
        t = np.where(fw, t, np.maximum(t, dv / p.a_max))
        return np.minimum(t, horizon)

    # 1) latch test with the preferred velocity, on every other-swarm pair in range
    q_slot = slot.take(pair_i.take(other))
    d = diff.take(other, axis=1)
    vj = vel.take(pair_j.take(other), axis=1)
    vi_q = vi.take(q_slot, axis=1)
    w = vj - 0.5 * vi_q
    ww, wb, bb = dot(w, w), dot(w, vj), dot(vj, vj)
    # the checked pairs: each other-swarm pair (i, j), and with a hull also (m, j) for every mate m
    # of i, displaced by p_m − p_i and flying i's candidate; `first` starts each (i, j) block
    rel, src, first = hull_pairs(d[3:], q_slot, m, slot, pair_i, diff, mates)
    if src is not None:
        vj, w, ww, wb, bb = vj.take(src, axis=1), w.take(src, axis=1), ww[src], wb[src], bb[src]
    pp, pw, pb = dot(rel, rel), dot(rel, w), dot(rel, vj)
    vu_pref = dot(vi, u_pref)
    cos_pref = np.where(moving, vu_pref / (np.where(moving, vi_n, 1.0) * v0), 1.0)
    t_pref = turn_time(cos_pref, vu_pref, fixed_wing.take(focal), vi_n * vi_n)
    v_slot = q_slot if src is None else q_slot.take(src)
    up_q = u_pref.take(v_slot, axis=1)
    mu2_pref = miss2(
        pp,
        pw,
        pb,
        ww,
        wb,
        bb,
        dot(rel, up_q),
        dot(w, up_q),
        dot(vj, up_q),
        v0 * v0,
        t_pref.take(v_slot),
        horizon,
    )
    peer = pair_j.take(other)
    allowance = stale_allowance(age, peer if src is None else peer.take(src), bb, fixed_wing, q, p)
    thr = p.d0 + np.where(latched.take(other), q.b_off, q.b_on)
    if src is not None:
        thr = thr.take(src)
    if allowance is not None:
        thr = thr + allowance
    short = mu2_pref - thr * thr
    if first is not None:
        short = np.minimum.reduceat(short, first)
    bad = short < 0.0
    in_o[other[bad]] = True
    threats = np.bincount(q_slot[bad], minlength=m).astype(np.int64, copy=False)
    choosing = threats > 0
    if free and guard is not None and len(guard):  # step 8: a UAV that closes a mate chooses too
        choosing = choosing | mate_closing(
            guard, slot, m, vel, vi, pair_i, pair_j, diff, u_pref, t_pref, q, p
        )
    conflicted = np.flatnonzero(choosing)
    if not len(conflicted):
        return direction, in_o, threats

    # 2) joint selection for the conflicted focal UAVs, against all their other-swarm pairs
    use = np.flatnonzero(choosing.take(v_slot))  # pairs are sorted by focal: blocks stay contiguous
    qs = v_slot.take(use)
    a_c, b_c, g_c, delta, gamma = candidate_grid(
        q.yaw_step, q.yaw_count, q.pitch_step, q.pitch_count, p.pitch_min, p.pitch_max
    )
    g_dir = goal_dir.take(conflicted, axis=1)
    h = np.stack((g_dir[0], g_dir[1], np.zeros(len(conflicted))))
    h_n = np.sqrt(dot(h, h))
    vh = vi_hat.take(conflicted, axis=1)
    v_h = np.stack((vh[0], vh[1], np.zeros(len(conflicted))))
    v_hn = np.sqrt(dot(v_h, v_h))
    level = h_n > 1e-6
    fallback = np.where(v_hn > 1e-6, v_h / np.where(v_hn > 1e-6, v_hn, 1.0), np.array([[1.0], [0.0], [0.0]]))
    h = np.where(level, h / np.where(level, h_n, 1.0), fallback)
    port = np.stack((-h[1], h[0], np.zeros(len(conflicted))))

    def griddot(x: F64, at: I64) -> F64:
        """(K, C) dots x·u_c/v0 of columns x (3, K) with the grid of conflicted slot `at` (K,)."""
        xh = dot(x, h.take(at, axis=1))
        xl = dot(x, port.take(at, axis=1))
        return cast(F64, xh[:, None] * a_c + xl[:, None] * b_c + x[2][:, None] * g_c)

    def alldot(x: F64, at: I64) -> F64:
        """(K, C_all) dots x·u [m·m/s]: u_pref, the current direction, then the grid."""
        extra = np.stack(
            (dot(x, u_pref.take(conflicted.take(at), axis=1)), v0 * dot(x, cur.take(at, axis=1))), axis=1
        )
        return np.concatenate((extra, v0 * griddot(x, at)), axis=1)

    cur = np.where(moving.take(conflicted), vh, g_dir)  # current direction (goal if hovering)
    k_all = np.arange(len(conflicted), dtype=np.int64)
    # focal terms (M', C): turn time, smoothness, deviation from the goal direction
    vu = alldot(vi.take(conflicted, axis=1), k_all)
    vn = vi_n.take(conflicted)
    mov = moving.take(conflicted)
    cos_turn = np.where(mov[:, None], vu / (np.where(mov, vn, 1.0)[:, None] * v0), 1.0)
    turn = turn_time(cos_turn, vu, fixed_wing.take(focal).take(conflicted)[:, None], (vn * vn)[:, None])
    dev = 1.0 - alldot(g_dir, k_all) / v0

    # pair terms (Q', C): the squared miss of every candidate
    k_q = np.searchsorted(conflicted, qs)  # conflicted index of each used pair
    rel_u, w_u, vj_u = rel.take(use, axis=1), w.take(use, axis=1), vj.take(use, axis=1)
    mu2 = miss2(
        pp.take(use)[:, None],
        pw.take(use)[:, None],
        pb.take(use)[:, None],
        ww.take(use)[:, None],
        wb.take(use)[:, None],
        bb.take(use)[:, None],
        alldot(rel_u, k_q),
        alldot(w_u, k_q),
        alldot(vj_u, k_q),
        v0 * v0,
        turn.take(k_q, axis=0),
        horizon,
    )
    starts = np.flatnonzero(np.r_[True, k_q[1:] != k_q[:-1]])
    if not len(use):  # only UAVs that close a mate, none with an other-swarm pair (step 8)
        mu = np.full(turn.shape, np.inf)
    elif allowance is None:
        mu = np.sqrt(np.minimum.reduceat(mu2, starts, axis=0))  # (M', C) joint miss
    else:  # the joint miss less each pair's allowance (= the line above where it is 0: √ is monotone)
        mu = np.minimum.reduceat(np.sqrt(mu2) - allowance.take(use)[:, None], starts, axis=0)
    if len(use) and len(starts) < len(conflicted):  # some choose for a mate only: no other-swarm pair
        full = np.full(turn.shape, np.inf)
        full[k_q.take(starts)] = mu
        mu = full

    const = np.concatenate(
        (np.zeros(_N_EXTRA), q.w_port * np.maximum(delta, 0.0) + q.w_pitch * gamma * gamma)
    )
    safe_d = p.d0 + q.b_on
    cost = q.w_dev * dev + q.w_smooth * (1.0 - cos_turn) + const
    cost = cost + np.where(mu < safe_d, q.w_unsafe + q.k_unsafe * (safe_d - mu), 0.0)
    if guard is not None and len(guard):
        cost = cost + q.k_mate * mate_shortfall(
            guard, slot, conflicted, vel, vi, pair_i, pair_j, diff, turn, alldot, q, p
        )
    best = np.argmin(cost, axis=1)
    # the chosen direction (3, M'): rebuild the candidate from its constants
    grid_k = np.maximum(best - _N_EXTRA, 0)
    chosen = (
        a_c.take(grid_k) * h + b_c.take(grid_k) * port + g_c.take(grid_k) * np.array([[0.0], [0.0], [1.0]])
    )
    chosen = np.where(best == 0, g_dir, np.where(best == 1, cur, chosen))
    direction = goal_dir.copy()
    direction[:, conflicted] = chosen
    return direction, in_o, threats


def aim_direction(enc: Encounter, q: VoParams, p: Params) -> F64:
    """(3, M) unit: the direction each focal UAV steers for without a conflict (step 0).

    "swarm": ĝ_i = unit((g − p_i) − (c_i − p_i)), c_i the centroid of i and its flocking neighbours
    S_i (its swarm within D_safe1; a mean over its pairs in pair order, as the cohesion term).
    """
    if q.aim == "own" or enc.to_goal is None:
        return enc.goal_dir
    mates = np.flatnonzero((enc.swarm[enc.pair_i] == enc.swarm[enc.pair_j]) & (enc.r < p.D_safe1))
    offset, count = mean_per_focal(enc.pair_i.take(mates), enc.diff[3:].take(mates, axis=1), enc.n)
    k = count.take(enc.focal)
    return unit(enc.to_goal - offset.take(enc.focal, axis=1) * (k / (k + 1.0)))


def stale_allowance(
    age: F64 | None, peer: I64, speed2: F64, fixed_wing: Bool, q: VoParams, p: Params
) -> F64 | None:
    """Per pair (Q,): what is added to the protected distance for the age of the peer's state [m].

    `peer` (Q,) are the fleet rows of the peers, `speed2` (Q,) their |v_j|² [m²/s²]. A state of
    age a > 0 gets k_age·drift(a) + k_noise·sigma, drift(a) = |v_j|·ω_max·a²/2 (fixed-wing) or
    a_max·a²/2 (quadrotor); a fresh one 0. None when every state is fresh (the rule as without ages).
    """
    if age is None:
        return None
    a = age.take(peer)
    stale = a > 0.0
    if not stale.any():
        return None
    omega = p.theta_max / p.dt
    rate = np.where(fixed_wing.take(peer), np.sqrt(speed2) * omega, p.a_max)  # lateral acceleration
    out: F64 = np.where(stale, q.k_age * (rate * (0.5 * a * a)) + q.k_noise * q.sigma, 0.0)
    return out


RULE = VoRule()


def hull_mates(enc: Encounter, q: VoParams) -> I64 | None:
    """The same-swarm pairs within `q.hull` (sorted, as the pairs), or None when the hull is off."""
    if q.hull <= 0.0:
        return None
    out: I64 = np.flatnonzero((enc.swarm[enc.pair_i] == enc.swarm[enc.pair_j]) & (enc.r < q.hull))
    return out


def hull_pairs(
    rel: F64, q_slot: I64, m: int, slot: I64, pair_i: I64, diff: F64, mates: I64 | None
) -> tuple[F64, I64 | None, I64 | None]:
    """The relative positions (3, V) of the checked pairs, the other-swarm pair of each (V,) and
    where each other-swarm pair's block starts (Q,); (rel, None, None) without a hull.

    Other-swarm pair o = (i, j) expands to (i, j) itself, then (m, j) for each mate m of i in pair
    order, with relative position (p_j − p_i) − (p_m − p_i): the mate flies i's candidate (step 7).
    Blocks follow the pairs, so they stay sorted by focal.
    """
    if mates is None or not len(mates):
        return rel, None, None
    mate_slot = slot.take(pair_i.take(mates))
    keep = mate_slot >= 0
    mate_slot, offsets = mate_slot[keep], diff[3:].take(mates[keep], axis=1)
    n_m = np.bincount(mate_slot, minlength=m)
    hull_n = n_m + 1  # per focal slot: itself, then its mates
    h_start = np.cumsum(hull_n) - hull_n
    table = np.zeros((3, int(hull_n.sum())))
    mate_rank = np.arange(len(mate_slot)) - (np.cumsum(n_m) - n_m).take(mate_slot)
    table[:, h_start.take(mate_slot) + 1 + mate_rank] = offsets
    reps = hull_n.take(q_slot)
    first = np.cumsum(reps) - reps
    src = np.repeat(np.arange(len(q_slot)), reps)
    within = np.arange(len(src)) - first.take(src)
    out: F64 = rel.take(src, axis=1) - table.take(h_start.take(q_slot.take(src)) + within, axis=1)
    return out, src, first


def guard_mates(enc: Encounter, q: VoParams) -> I64 | None:
    """The same-swarm pairs within `q.mate_radius` (sorted), or None when the mate guard is off."""
    if q.k_mate <= 0.0:
        return None
    out: I64 = np.flatnonzero((enc.swarm[enc.pair_i] == enc.swarm[enc.pair_j]) & (enc.r < q.mate_radius))
    return out


def mate_shortfall(
    guard: I64,
    slot: I64,
    conflicted: I64,
    vel: F64,
    vi: F64,
    pair_i: I64,
    pair_j: I64,
    diff: F64,
    turn: F64,
    alldot: Callable[[F64, I64], F64],
    q: VoParams,
    p: Params,
) -> F64:
    """(M', C) per conflicted focal and candidate: the largest shortfall [m] of a mate's miss within
    `mate_horizon` below min(d0 + mate_margin, its distance now), the mate flying straight (step 8)."""
    out = np.zeros(turn.shape)
    g_slot = slot.take(pair_i.take(guard))
    k_all = np.searchsorted(conflicted, g_slot)
    inside = k_all < len(conflicted)
    keep = inside & (conflicted.take(np.where(inside, k_all, 0)) == g_slot)
    sel, k_g = guard[keep], k_all[keep]
    if not len(sel):
        return out
    horizon = q.mate_horizon
    rel = diff[3:].take(sel, axis=1)
    vj = vel.take(pair_j.take(sel), axis=1)
    w = vj - 0.5 * vi.take(conflicted.take(k_g), axis=1)
    pp = dot(rel, rel)
    mu2 = miss2(
        pp[:, None],
        dot(rel, w)[:, None],
        dot(rel, vj)[:, None],
        dot(w, w)[:, None],
        dot(w, vj)[:, None],
        dot(vj, vj)[:, None],
        alldot(rel, k_g),
        alldot(w, k_g),
        alldot(vj, k_g),
        p.v0 * p.v0,
        np.minimum(turn.take(k_g, axis=0), horizon),
        horizon,
    )
    want = np.minimum(p.d0 + q.mate_margin, np.sqrt(pp))
    np.maximum.at(out, k_g, np.maximum(want[:, None] - np.sqrt(mu2), 0.0))
    return out


def mate_closing(
    guard: I64,
    slot: I64,
    m: int,
    vel: F64,
    vi: F64,
    pair_i: I64,
    pair_j: I64,
    diff: F64,
    u_pref: F64,
    t_pref: F64,
    q: VoParams,
    p: Params,
) -> Bool:
    """(M,) whether a focal UAV's preferred velocity closes a mate (same swarm, within
    `mate_radius`) below min(d0 + mate_margin, its distance now) within `mate_horizon` (step 8)."""
    g_slot = slot.take(pair_i.take(guard))
    keep = g_slot >= 0
    sel, k_g = guard[keep], g_slot[keep]
    out = np.zeros(m, dtype=np.bool_)
    if not len(sel):
        return out
    horizon = q.mate_horizon
    rel = diff[3:].take(sel, axis=1)
    vj = vel.take(pair_j.take(sel), axis=1)
    w = vj - 0.5 * vi.take(k_g, axis=1)
    up = u_pref.take(k_g, axis=1)
    pp = dot(rel, rel)
    mu2 = miss2(
        pp,
        dot(rel, w),
        dot(rel, vj),
        dot(w, w),
        dot(w, vj),
        dot(vj, vj),
        dot(rel, up),
        dot(w, up),
        dot(vj, up),
        p.v0 * p.v0,
        np.minimum(t_pref.take(k_g), horizon),
        horizon,
    )
    want = np.minimum(p.d0 + q.mate_margin, np.sqrt(pp))
    out[k_g[np.sqrt(mu2) < want]] = True
    return out


def boost(enc: Encounter, q: VoParams, p: Params) -> F64 | None:
    """(3, M) the extra intra-swarm repulsion of step 9, or None when it is off."""
    if q.k_boost <= 0.0:
        return None
    n = enc.n
    near = np.zeros(n, dtype=np.bool_)
    near[enc.pair_i[enc.other[enc.r[enc.other] < q.boost_trigger]]] = True
    sel = np.flatnonzero(
        (enc.swarm[enc.pair_i] == enc.swarm[enc.pair_j]) & (enc.r < q.boost_reach) & near[enc.pair_i]
    )
    if not len(sel):
        return np.zeros((3, len(enc.focal)))
    r = enc.r.take(sel)
    away = -enc.diff[3:].take(sel, axis=1) / np.maximum(r, p.r_min)
    f, _ = mean_per_focal(enc.pair_i.take(sel), (q.k_boost * psi(r, q.boost_reach, p.r_min)) * away, n)
    out: F64 = f.take(enc.focal, axis=1)
    return out
