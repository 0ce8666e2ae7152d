"""The compiled step: `zenswarm.model.decide` transcribed to numba, one scalar function per NumPy one.

Why numba: it installs from wheels (no compiler), compiles the same Python source with LLVM, caches
the machine code on disk (`cache=True`), and with fastmath off LLVM neither reorders nor fuses
(no FMA contraction) floating-point operations, so a transcription that keeps the NumPy path's
operand order gives the same IEEE results. The NumPy path (`zenswarm.model`, `zenswarm.vectors`,
`zenswarm.laws`, `zenswarm.constraints`, `zenswarm.avoidance.paper`, `zenswarm.avoidance.vo`) stays
the reference; each `_name` below mirrors the function of that name there, and the conformance
tests (tests/test_compiled.py) hold the two paths bit-equal for every rule and model variant.

Order of the sums: NumPy sums pair terms per focal UAV with `np.bincount`, which starts from 0.0
and adds the terms one by one in pair order; here each focal UAV's block of pairs is walked in the
same order, from 0.0. The vector helpers sum components left to right, as `zenswarm.vectors`.

The one transcendental path: with a command lag (`tau_c > 0`, κ < 1) the fixed-wing turn of
`zenswarm.constraints._turn_limited` calls arccos, cos and sin; here they are libm's (`math`), in
NumPy the SIMD loops of `np.arccos`/`np.cos`/`np.sin`, which may differ by a few ulps (bounded in
tests/test_compiled.py). Everything else, including the default path, is + − × ÷ √ and comparisons.

`decide` has the signature of `zenswarm.model.decide` and picks the path: compiled when numba is
importable, the rule is a shipped one ("paper", "vo") and `ZENSWARM_ENGINE` is not "numpy"; the
NumPy reference otherwise. The engine, the batched engine and the UAV process all call it, so the
runtimes stay bit-equal on whichever path is the default.
"""

from __future__ import annotations

import math
import os
import sys
from functools import lru_cache
from typing import Any

import numpy as np

from zenswarm import model
from zenswarm.kernel_layout import (
    I_AIM_SWARM,
    I_COUNT,
    I_EQ32,
    I_EXCLUSIVE,
    I_FRICTION,
    I_H_ONLY,
    I_HAS_AGE,
    I_KEEPS_VELOCITY,
    I_MATE_FREE,
    I_NET,
    I_RULE,
    I_UNIT_TARGET,
    S_A_MAX,
    S_A_TOR,
    S_BRAKE_2A,
    S_BRAKE_KNEE,
    S_BRAKE_OFFSET,
    S_C_TOR,
    S_COS_PMAX,
    S_COS_PMIN,
    S_COS_THETA,
    S_COUNT,
    S_D0,
    S_D_SAFE1,
    S_D_SAFE2,
    S_D_SEP,
    S_DT,
    S_HULL,
    S_INV_SQRT_DSAFE2,
    S_INV_SQRT_DSEP,
    S_K_AGE,
    S_K_MATE,
    S_K_NOISE,
    S_K_TOR,
    S_K_UNSAFE,
    S_KAPPA,
    S_MATE_HORIZON,
    S_MATE_RADIUS,
    S_MATE_WANT,
    S_MAX_AGE,
    S_OFF,
    S_OMEGA,
    S_ON,
    S_OVERTAKE,
    S_R0_TOR,
    S_R_MIN,
    S_SAFE_D,
    S_SIGMA,
    S_SIN_MIN,
    S_SIN_PMAX,
    S_SIN_PMIN,
    S_SIN_THETA,
    S_TAU_H,
    S_THETA_MAX,
    S_V0,
    S_V0V0,
    S_V_TOR,
    S_W_DEV,
    S_W_SMOOTH,
    S_W_UNSAFE,
)
from zenswarm.model import Decision, Fleet, Gains
from zenswarm.params import Params
from zenswarm.vectors import EPS, F64, I64, Bool

ENV = "ZENSWARM_ENGINE"
"""Environment switch of the step: "numpy" (the reference) or "compiled" (the default when numba is
installed)."""


@lru_cache(maxsize=1)
def _kernels() -> Any:
    """The numba module of kernels, or None when numba is not installed (imported on first use)."""
    try:
        from zenswarm import kernels as k
    except ImportError:  # numba missing
        return None
    return k


def available() -> bool:
    """Whether the compiled step can run (numba importable)."""
    return _kernels() is not None


def default_path() -> str:
    """ "compiled" or "numpy": what `decide` uses for a shipped rule (env `ZENSWARM_ENGINE`)."""
    wanted = os.environ.get(ENV, "").strip().lower()
    if wanted == "numpy":
        return "numpy"
    if wanted not in ("", "compiled", "auto"):
        raise ValueError(f'{ENV}={wanted!r}: use "numpy" or "compiled"')
    return "compiled" if available() else "numpy"


COMPILED_AGENT_PROCESSES = 32
"""A run of at most this many UAV processes flies the compiled step in each of them (numba adds
≈ 50 MB of private memory per process, and LLVM's ≈ 110 MB library, which processes share)."""

COMPILED_AGENT_MIN_STEPS = 5000
"""...and only where a process flies at least this many agent-steps (its UAVs × the run's steps to
t_max): loading the cached kernel costs a process ≈ 1.1 CPU s, and the compiled step saves ≈ 0.25 ms
per UAV and tick, so one UAV of a shorter run (paper-4 is 1549 steps) would spend more CPU on
numba's start-up than it saves; ten UAVs of one process (`launch --per-process 10`) pay it once."""


SHORT_RUN_AGENT_STEPS = 30_000
"""A run of at most this many agent-steps (UAVs × steps to t_max) flies the NumPy step when numba is
not loaded yet: loading it (≈ 0.3 s of import and ≈ 0.5 s to ready its CPU target for the cached
machine code, CPU time) costs more than such a run on the NumPy path (≈ 10-30 µs per agent-step at
small N)."""


def engine_path(n: int, steps: int, p: Params) -> str:
    """The step of an in-process run of `n` UAVs over at most `steps` steps (`path=None` in the engine).

    `default_path()`, except that a short run whose paths are bit-equal (no command lag, `tau_c` = 0)
    flies the NumPy reference while numba is not loaded and `ZENSWARM_ENGINE` does not ask for the
    compiled step: the results are the same, and `zenswarm simulate` of a small scene need not pay
    numba's start-up.
    """
    wanted = os.environ.get(ENV, "").strip().lower()
    short = n * steps <= SHORT_RUN_AGENT_STEPS
    if wanted in ("", "auto") and short and p.tau_c == 0 and "zenswarm.kernels" not in sys.modules:
        return "numpy"  # (without importing numba to ask whether it is there)
    return default_path()


def agent_path(p: Params, processes: int | None = None, uavs: int | None = None) -> str:
    """The step of a UAV process of a run of `uavs` UAVs in `processes` UAV processes (None:
    unknown; one UAV per process), bit-equal to the engine's default path.

    The two paths are bit-equal except for the command-lag turn (`tau_c` > 0). A UAV process flies
    the compiled step when the engine's default is compiled and the run has at most
    `COMPILED_AGENT_PROCESSES` UAV processes (the compiled single-UAV step costs ≈ 25 µs against
    ≈ 200 µs of NumPy call overhead; numba's memory, counted per process, stays bounded) and each
    flies at least `COMPILED_AGENT_MIN_STEPS` agent-steps (numba's start-up pays), or `p` has a
    command lag, or `ZENSWARM_ENGINE=compiled` asks for it; otherwise the NumPy reference.
    """
    wanted = os.environ.get(ENV, "").strip().lower()
    if wanted == "numpy" or not supports(p):
        return "numpy"
    few = processes is not None and processes <= COMPILED_AGENT_PROCESSES
    per_process = 1 if processes is None or uavs is None else -(-uavs // processes)
    long = p.max_steps * per_process >= COMPILED_AGENT_MIN_STEPS
    if wanted == "compiled" or p.tau_c > 0 or (few and long):
        return default_path()
    return "numpy"


def warm(p: Params) -> None:
    """Load the compiled step for `p`'s model (from numba's cache, ≈ 0.5 s; compiling it into the
    cache if it is not there, ≈ 16 CPU-seconds, once) by deciding for a fleet of one UAV."""
    one = np.zeros((1, 3))
    fleet = Fleet(
        pos=one,
        vel=one + 1.0,
        swarm=np.zeros(1, dtype=np.int64),
        goal=one,
        fixed_wing=np.ones(1, dtype=np.bool_),
    )
    none = np.zeros(0, dtype=np.int64)
    compiled_decide(fleet, np.zeros(1, dtype=np.int64), none, none, np.zeros(0, dtype=np.bool_), p)


def supports(p: Params) -> bool:
    """Whether the compiled step implements `p`'s model: the shipped rules, every model variant and
    vo's mate guard (`k_mate` finite, `mate_free`), but not vo's NumPy-only boost (`k_boost` > 0:
    that flies the NumPy reference)."""
    if not (p.rule.name in ("paper", "vo") and type(p.avoidance).__module__.startswith("zenswarm.avoidance")):
        return False
    q = p.avoidance
    return not (p.rule.name == "vo" and (q.k_boost > 0.0 or not math.isfinite(q.k_mate)))


def decide(
    fleet: Fleet,
    focal: I64,
    pair_i: I64,
    pair_j: I64,
    latched: Bool,
    p: Params,
    gains: Gains | None = None,
    *,
    path: str | None = None,
) -> Decision:
    """`zenswarm.model.decide` on the default path (`default_path`) or on `path` ("numpy", "compiled")."""
    chosen = default_path() if path is None else path
    if chosen == "numpy" or not supports(p):
        return model.decide(fleet, focal, pair_i, pair_j, latched, p, gains)
    k = _kernels()
    if k is None:
        raise RuntimeError("the compiled step needs numba (pip install numba)")
    return compiled_decide(fleet, focal, pair_i, pair_j, latched, p, gains)


# -- arguments of the kernel --------------------------------------------------------------------


@lru_cache(maxsize=64)
def kernel_args(p: Params) -> tuple[F64, I64, F64, F64, F64, F64]:
    """(sc, ic, grid A, grid B, grid G, const) of `p`: the kernel's scalars, flags and vo grid.

    Every scalar that the NumPy path computes in Python (1/√R, a/p, cos θ_max, …) is computed here
    the same way, so the kernel gets the same double.
    """
    sc = np.zeros(S_COUNT)
    ic = np.zeros(I_COUNT, dtype=np.int64)
    q: Any = p.avoidance
    is_vo = p.rule.name == "vo"
    sc[S_D_SAFE1], sc[S_D_SAFE2], sc[S_D_SEP], sc[S_R_MIN] = p.D_safe1, p.D_safe2, p.d_sep, p.r_min
    sc[S_INV_SQRT_DSEP] = 1.0 / math.sqrt(p.d_sep)
    sc[S_INV_SQRT_DSAFE2] = 1.0 / math.sqrt(p.D_safe2)
    sc[S_V_TOR], sc[S_R0_TOR], sc[S_A_TOR], sc[S_K_TOR], sc[S_C_TOR] = (
        p.v_tor,
        p.r0_tor,
        p.a_tor,
        p.k_tor,
        p.C_tor,
    )
    a, kp = p.a_tor, p.k_tor
    sc[S_BRAKE_KNEE] = a / kp
    sc[S_BRAKE_OFFSET] = a * a / (kp * kp)
    sc[S_BRAKE_2A] = 2.0 * a
    sc[S_D0], sc[S_TAU_H] = p.d0, p.tau_h
    sc[S_V0], sc[S_A_MAX], sc[S_DT] = p.v0, p.a_max, p.dt
    sc[S_KAPPA] = 1.0 if p.tau_c == 0 else min(1.0, p.dt / p.tau_c)
    sc[S_THETA_MAX] = p.theta_max
    sc[S_COS_THETA], sc[S_SIN_THETA] = math.cos(p.theta_max), math.sin(p.theta_max)
    sc[S_SIN_PMAX], sc[S_SIN_PMIN] = math.sin(p.pitch_max), math.sin(p.pitch_min)
    sc[S_COS_PMAX], sc[S_COS_PMIN] = math.cos(p.pitch_max), math.cos(p.pitch_min)
    sc[S_OMEGA] = p.theta_max / p.dt
    sc[S_V0V0] = p.v0 * p.v0
    ic[I_FRICTION] = p.alignment_mode == "friction"
    ic[I_UNIT_TARGET] = p.target_mode == "unit"
    ic[I_EXCLUSIVE] = p.combine == "exclusive"
    ic[I_KEEPS_VELOCITY] = p.rule.conflict_keeps == "velocity"
    ic[I_NET] = p.inter_sep_net
    grid: tuple[F64, ...] = (np.zeros(0),) * 4
    if is_vo:
        from zenswarm.avoidance.vo import _N_EXTRA, candidate_grid

        ic[I_RULE] = 1
        ic[I_AIM_SWARM] = q.aim == "swarm"
        sc[S_ON], sc[S_OFF] = q.b_on, q.b_off
        sc[S_W_DEV], sc[S_W_SMOOTH], sc[S_W_UNSAFE], sc[S_K_UNSAFE] = (
            q.w_dev,
            q.w_smooth,
            q.w_unsafe,
            q.k_unsafe,
        )
        sc[S_K_AGE], sc[S_K_NOISE], sc[S_SIGMA] = q.k_age, q.k_noise, q.sigma
        sc[S_MAX_AGE] = q.max_age
        sc[S_SAFE_D] = p.d0 + q.b_on
        sc[S_HULL] = q.hull
        sc[S_K_MATE], sc[S_MATE_RADIUS], sc[S_MATE_HORIZON] = q.k_mate, q.mate_radius, q.mate_horizon
        sc[S_MATE_WANT] = p.d0 + q.mate_margin
        ic[I_MATE_FREE] = q.mate_free
        a_c, b_c, g_c, delta, gamma = candidate_grid(
            q.yaw_step, q.yaw_count, q.pitch_step, q.pitch_count, p.pitch_min, p.pitch_max
        )
        const = np.concatenate(
            (np.zeros(_N_EXTRA), q.w_port * np.maximum(delta, 0.0) + q.w_pitch * gamma * gamma)
        )
        grid = (np.ascontiguousarray(a_c), np.ascontiguousarray(b_c), np.ascontiguousarray(g_c), const)
    else:
        sc[S_ON], sc[S_OFF] = q.m_on, q.m_off
        sc[S_SIN_MIN], sc[S_OVERTAKE] = q.sin_min, q.overtake_miss_min
        ic[I_H_ONLY] = q.direction == "h_only"
        ic[I_EQ32] = q.magnitude == "eq32_literal"
    return sc, ic, grid[0], grid[1], grid[2], grid[3]


def row_gains(p: Params, n: int, gains: Gains | None) -> tuple[F64, F64, F64]:
    """Per fleet row: w (4, N), k (N,) and the rule gain k_cpa (N,) (the scalars of `p` if no `gains`)."""
    if gains is None:
        w = np.empty((4, n))
        w[0], w[1], w[2], w[3] = p.w1, p.w2, p.w3, p.w4
        k = np.full(n, p.k)
        kc = np.full(n, p.rule.gains(p.avoidance, p).get("k_cpa", 0.0))
        return w, k, kc
    w = np.ascontiguousarray(gains.w, dtype=np.float64)
    k = np.ascontiguousarray(gains.k, dtype=np.float64)
    given = gains.rule.get("k_cpa")
    kc = np.full(n, p.rule.gains(p.avoidance, p).get("k_cpa", 0.0)) if given is None else given
    return w, k, np.ascontiguousarray(kc, dtype=np.float64)


def _model_args(p: Params, n: int, gains: Gains | None, *, has_age: bool = False) -> tuple[Any, ...]:
    """The kernels' trailing arguments for `p` and a fleet of `n` rows: the row gains w, kk, kc
    (`row_gains`), then sc, ic, a_c, b_c, g_c, const (`kernel_args`; ic flags ages with `has_age`)."""
    sc, ic, a_c, b_c, g_c, const = kernel_args(p)
    if has_age:
        ic = ic.copy()
        ic[I_HAS_AGE] = 1
    return (*row_gains(p, n, gains), sc, ic, a_c, b_c, g_c, const)


@lru_cache(maxsize=256)
def _own_model_args(p: Params, n: int, has_age: bool) -> tuple[Any, ...]:
    """`_model_args` of `p`'s own gains, cached: a UAV process decides with the same ones every tick
    (the kernels only read them)."""
    return _model_args(p, n, None, has_age=has_age)


def _static_args(swarm: I64, goal: F64, fixed_wing: Bool) -> tuple[Any, ...]:
    """A fleet's swarm codes, goals [m] and fixed-wing flags as the kernels take them."""
    return _writable(swarm, np.int64), _writable(goal, np.float64), _writable(fixed_wing, np.bool_)


def compiled_decide(
    fleet: Fleet, focal: I64, pair_i: I64, pair_j: I64, latched: Bool, p: Params, gains: Gains | None = None
) -> Decision:
    """`zenswarm.model.decide` by the compiled kernel (every pair's focal must be in `focal`)."""
    k = _kernels()
    n = len(fleet.pos)
    has_age = fleet.age is not None and len(fleet.age) > 0
    age = np.ascontiguousarray(fleet.age, dtype=np.float64) if has_age else np.zeros(n)
    # (a UAV's swarm codes are read-only: `_writable` keeps one signature, one cached kernel)
    swarm, goal, fixed_wing = _static_args(fleet.swarm, fleet.goal, fleet.fixed_wing)
    vel, lat, thr = k.decide_pairs(
        np.ascontiguousarray(fleet.pos, dtype=np.float64),
        np.ascontiguousarray(fleet.vel, dtype=np.float64),
        swarm,
        goal,
        fixed_wing,
        age,
        np.ascontiguousarray(focal, dtype=np.int64),
        _writable(pair_i, np.int64),
        _writable(pair_j, np.int64),
        np.ascontiguousarray(latched, dtype=np.bool_),
        *(_own_model_args(p, n, has_age) if gains is None else _model_args(p, n, gains, has_age=has_age)),
    )
    return Decision(vel=vel, latched=lat, threats=thr)


def run_steps(
    pos: F64,
    vel: F64,
    static: tuple[I64, F64, Bool],
    latch_keys: I64,
    dense: bool,
    reach: float,
    p: Params,
    out_pos: F64,
    out_vel: F64,
) -> I64:
    """`len(out_pos)` engine steps in one compiled call (`zenswarm.kernels.run_steps`): the UAVs'
    (n, 3) `pos`/`vel` are updated in place, each step's state written to out_pos/out_vel (K, n, 3);
    candidate pairs are dense (`dense`) or from a cell list of side `reach`; `latch_keys` are the
    sorted keys i·n + j of the latched pairs; returns them after the last step."""
    k = _kernels()
    out: I64 = k.run_steps(
        pos,
        vel,
        *_static_args(*static),
        _writable(latch_keys, np.int64),
        dense,
        reach,
        *_model_args(p, len(pos), None),
        out_pos,
        out_vel,
    )
    return out


def run_stack_steps(
    pos: F64,
    vel: F64,
    static: tuple[I64, F64, Bool],
    pairs: tuple[I64, I64],
    latched: Bool,
    p: Params,
    gains: Gains | None,
    out_pos: F64,
    out_vel: F64,
    reach: float = 0.0,
    skin: float = 0.0,
) -> Bool:
    """`len(out_pos)` steps of a stacked fleet in one compiled call (`zenswarm.kernels.run_stack_steps`):
    the (n, 3) `pos` [m] / `vel` [m/s] are updated in place and each step's state written to
    out_pos/out_vel (K, n, 3); `pairs` are the fixed candidate pairs, sorted by (i, j), `latched`
    each pair's latch before the first step; `gains` the per-row gains (`row_gains`). With `reach`
    > 0 [m] (`engine.pair_reach`), each step decides on a Verlet list of the pairs within reach +
    `skin` [m], bit-equal to deciding on all of them. Returns the latches after the last step."""
    k = _kernels()
    out: Bool = k.run_stack_steps(
        pos,
        vel,
        *_static_args(*static),
        _writable(pairs[0], np.int64),
        _writable(pairs[1], np.int64),
        _writable(latched, np.bool_),
        float(reach),
        float(skin),
        *_model_args(p, len(pos), gains),
        out_pos,
        out_vel,
    )
    return out


def score_pairs(
    pos: F64,
    vel: F64,
    speed: F64,
    act: Bool,
    codes: I64,
    d_col: float,
    d0: float,
    dist: F64,
    risk: I64,
    cos_sum: F64,
    cnt_i: I64,
    min_i: F64,
    cnt_s: I64,
    min_s: F64,
) -> None:
    """The pair pass of the optimiser's batched scoring (`zenswarm.kernels.score_pairs`) over the
    samples of pos/vel (m, N, 3) [m, m/s]; writes dist (P, m) [m] and the per-sample outputs."""
    _kernels().score_pairs(
        pos,
        vel,
        speed,
        act,
        _writable(codes, np.int64),
        d_col,
        d0,
        dist,
        risk,
        cos_sum,
        cnt_i,
        min_i,
        cnt_s,
        min_s,
    )


def _writable(x: Any, dtype: Any) -> Any:
    """`x` as a contiguous writable array of `dtype` (numba compiles read-only arrays separately)."""
    out = np.ascontiguousarray(x, dtype=dtype)
    return out if out.flags.writeable else out.copy()


__all__ = [
    "EPS",
    "available",
    "compiled_decide",
    "decide",
    "default_path",
    "engine_path",
    "kernel_args",
    "run_stack_steps",
    "supports",
]
