"""The model step in plain C (benchmarks/c/step.c, the paper rule, dense pairs), for `benchmarks.engine`.

`build()` compiles step.c with the system compiler (`cc`, or `$CC`) at ``-O2 -ffp-contract=off``
into a temporary folder and loads it with ctypes; it returns None (and `why_not` says why) when no
compiler is found or the build fails. `CStep(engine)` starts from an engine's current state, like
`benchmarks.baseline_loop.LoopEngine`, and `run(steps)` flies up to `steps` steps in one C call.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from zenswarm.avoidance.paper import PaperParams
from zenswarm.engine import Engine

SOURCE = Path(__file__).resolve().parent / "c" / "step.c"
FLAGS_CC = ["-O2", "-ffp-contract=off", "-fPIC", "-shared"]
"""No FMA contraction, no fast-math: the C step keeps the IEEE operations of the Python loop."""

why_not = ""
"""Why `build()` returned None (empty if it did not)."""

_P = ctypes.POINTER


@lru_cache(maxsize=1)
def build() -> ctypes.CDLL | None:
    """The compiled step.c, or None when there is no C compiler or the build fails."""
    global why_not
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        why_not = "no C compiler (cc, gcc, clang or $CC) found"
        return None
    folder = Path(tempfile.mkdtemp(prefix="zenswarm-cstep-"))
    atexit.register(shutil.rmtree, folder, True)
    lib = folder / "step.so"
    done = subprocess.run(
        [cc, *FLAGS_CC, "-o", str(lib), str(SOURCE), "-lm"], capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        why_not = f"{cc} failed: {done.stderr.strip()[:500]}"
        return None
    dll = ctypes.CDLL(str(lib))
    f64, i64 = _P(ctypes.c_double), _P(ctypes.c_int64)
    dll.zs_run_steps.restype = ctypes.c_int64
    dll.zs_run_steps.argtypes = [
        ctypes.c_int64, ctypes.c_int64, f64, f64, i64, f64, i64, i64, i64, i64, i64,
        ctypes.c_int64, ctypes.c_int64, f64, i64,
    ]  # fmt: skip
    return dll


def scalars_and_flags(engine: Engine) -> tuple[np.ndarray, np.ndarray]:
    """step.c's `P_*` scalars and `F_*` flags of the engine's parameters (the paper rule only)."""
    p = engine.params
    q = p.avoidance
    if not isinstance(q, PaperParams):
        raise ValueError("the C step implements the paper rule only")
    k_cpa = p.rule.gains(q, p)["k_cpa"]
    kappa = 1.0 if p.tau_c == 0 else min(1.0, p.dt / p.tau_c)
    scalars = [
        p.D_safe1, p.D_safe2, p.d_sep, p.r_min, p.v_tor, p.r0_tor, p.a_tor, p.k_tor, p.C_tor, p.tau_h,
        p.d0, q.m_on, q.m_off, k_cpa, p.k, p.w1, p.w2, p.w3, p.w4, p.dt, p.v0, p.a_max, kappa,
        p.theta_max, p.pitch_min, p.pitch_max, p.goal_radius, q.sin_min, q.overtake_miss_min,
    ]  # fmt: skip
    flags = [
        p.alignment_mode == "plain",
        q.direction == "h_only",
        q.magnitude == "eq32_literal",
        p.combine == "exclusive",
        p.target_mode == "unit",
        bool(p.inter_sep_net),
    ]
    return np.array(scalars, dtype=np.float64), np.array(flags, dtype=np.int64)


class CStep:
    """The state of an engine, stepped by step.c."""

    def __init__(self, engine: Engine, latch_per_uav: int = 64) -> None:
        dll = build()
        if dll is None:
            raise RuntimeError(f"the C step is not available: {why_not}")
        self._dll = dll
        f = engine.fleet
        n = len(engine.pos)
        self.n = n
        self.pos = np.ascontiguousarray(engine.pos, dtype=np.float64).copy()
        self.vel = np.ascontiguousarray(engine.vel, dtype=np.float64).copy()
        self.swarm = np.ascontiguousarray(f.swarm, dtype=np.int64).copy()
        self.goal = np.ascontiguousarray(f.goal, dtype=np.float64).copy()
        self.fixed_wing = np.ascontiguousarray(f.fixed_wing, dtype=np.int64).copy()
        self.active = np.flatnonzero(engine.active).astype(np.int64)
        self.n_active = np.array([len(self.active)], dtype=np.int64)
        self.active = np.concatenate([self.active, np.zeros(n - len(self.active), dtype=np.int64)])
        cap = max(latch_per_uav * n, len(engine.latch_keys), 1)
        self.latch = np.zeros(cap, dtype=np.int64)
        self.latch[: len(engine.latch_keys)] = np.sort(engine.latch_keys)
        self.n_latch = np.array([len(engine.latch_keys)], dtype=np.int64)
        self.n_swarms = int(self.swarm.max()) + 1 if n else 1
        self.scalars, self.flags = scalars_and_flags(engine)

    def run(self, steps: int) -> int:
        """Fly up to `steps` steps (fewer if every UAV arrives); the steps flown."""
        f64, i64 = _P(ctypes.c_double), _P(ctypes.c_int64)

        def ptr(a: np.ndarray, t: type) -> object:
            return a.ctypes.data_as(t)

        done = int(
            self._dll.zs_run_steps(
                steps,
                self.n,
                ptr(self.pos, f64),
                ptr(self.vel, f64),
                ptr(self.swarm, i64),
                ptr(self.goal, f64),
                ptr(self.fixed_wing, i64),
                ptr(self.active, i64),
                ptr(self.n_active, i64),
                ptr(self.latch, i64),
                ptr(self.n_latch, i64),
                len(self.latch),
                self.n_swarms,
                ptr(self.scalars, f64),
                ptr(self.flags, i64),
            )
        )
        if done < 0:
            raise RuntimeError("the C step ran out of latch capacity")
        return done

    @property
    def latch_keys(self) -> np.ndarray:
        return self.latch[: int(self.n_latch[0])].copy()

    @property
    def active_ids(self) -> np.ndarray:
        return self.active[: int(self.n_active[0])].copy()


def available() -> bool:
    return build() is not None


__all__ = ["CStep", "available", "build", "scalars_and_flags", "why_not"]
