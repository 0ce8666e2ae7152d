"""The compiled step (`zenswarm.compiled`) against the NumPy reference (`zenswarm.model.decide`).

(a) one decision: bit-equal for every rule and model variant of tests/test_model_equivalence.py on
    random fleets and exact reversals, except the command-lag turn (`tau_c` > 0: arccos/cos/sin,
    libm against NumPy's SIMD loops), whose velocities are bounded within 1e-14 m/s, same latches;
(b) one focal UAV (a UAV process) equals all focal on the compiled path too, bit for bit;
(c) whole runs: engine, batched engine (its multi-step stack too) and imperfect links give bit-equal
    trajectories on both paths;
(d) the switch: ZENSWARM_ENGINE=numpy selects the reference.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest

from benchmarks.scenes import grid_scene
from tests.test_model_equivalence import TYPES, VARIANTS, random_fleet
from zenswarm import compiled
from zenswarm.comm import CommParams
from zenswarm.engine import interaction_range, pair_reach, simulate
from zenswarm.model import Fleet, Gains, decide, dense_pairs
from zenswarm.optimize.batch import run_blocks
from zenswarm.params import Params
from zenswarm.scenario import Scenario
from zenswarm.trajectory import Trajectory

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TRANSCENDENTAL = {"tau_c", "vo_tau_c", "agile"}
"""Variants with a command lag: the fixed-wing turn calls arccos/cos/sin (module docstring)."""
LAG_BOUND = 1e-14
"""|Δv| bound [m/s] of one decision on the command-lag path (observed: ≤ 9e-16)."""


def both(fleet: Fleet, focal: np.ndarray, latch: np.ndarray, p: Params) -> tuple[object, object]:
    n = len(fleet.pos)
    pi, pj = dense_pairs(n, focal)
    lat = latch[pi, pj]
    return decide(fleet, focal, pi, pj, lat, p), compiled.compiled_decide(fleet, focal, pi, pj, lat, p)


MATE_GUARDED = {v for v in VARIANTS if v.startswith("vo_mate")} | {"vo"}
"""Variants with vo's mate guard on (step 8 of zenswarm.avoidance.vo; "vo": its default)."""


def guard_off(p: Params) -> Params:
    """`p` with vo's mate guard off (k_mate = 0), everything else the same."""
    return msgspec.structs.replace(p, avoidance=msgspec.structs.replace(p.avoidance, k_mate=0.0))


def guard_changed(fleet: Fleet, latch: np.ndarray, p: Params) -> int:
    """How many UAVs of `fleet` the mate guard of `p` turns to another velocity (NumPy reference)."""
    n = len(fleet.pos)
    focal = np.arange(n, dtype=np.int64)
    pi, pj = dense_pairs(n, focal)
    on = decide(fleet, focal, pi, pj, latch[pi, pj], p)
    off = decide(fleet, focal, pi, pj, latch[pi, pj], guard_off(p))
    same = (on.vel == off.vel) | (np.isnan(on.vel) & np.isnan(off.vel))
    return int((~same).any(axis=1).sum())


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("types", TYPES)
def test_compiled_decision_equals_numpy(variant: str, types: str) -> None:
    p = Params().with_overrides(VARIANTS[variant], source="test")
    assert compiled.supports(p)
    rng = np.random.default_rng([sorted(VARIANTS).index(variant), TYPES.index(types), 17])
    threats = 0
    changed = 0  # decisions the mate guard changes: the guard's terms are exercised, not only its switch
    for _ in range(4):
        fleet = random_fleet(rng, types)
        n = len(fleet.pos)
        latch = rng.random((n, n)) < 0.3
        ref, got = both(fleet, np.arange(n, dtype=np.int64), latch, p)
        if variant in MATE_GUARDED:
            changed += guard_changed(fleet, latch, p)
        assert np.array_equal(ref.latched, got.latched)  # type: ignore[attr-defined]
        assert np.array_equal(ref.threats, got.threats)  # type: ignore[attr-defined]
        if variant in TRANSCENDENTAL:
            assert np.abs(ref.vel - got.vel).max() <= LAG_BOUND  # type: ignore[attr-defined]
        else:
            assert np.array_equal(ref.vel, got.vel), np.abs(ref.vel - got.vel).max()  # type: ignore[attr-defined]
        threats += int(ref.threats.sum())  # type: ignore[attr-defined]
    assert threats > 0
    assert changed > 0 or variant not in MATE_GUARDED


@pytest.mark.parametrize("variant", sorted(set(VARIANTS) - TRANSCENDENTAL))
def test_compiled_decision_equals_numpy_on_exact_reversals(variant: str) -> None:
    p = Params().with_overrides(VARIANTS[variant], source="test")
    fleet = Fleet(
        pos=np.array([[0.0, 0.0, 0.0], [40.0, 5.0, 0.0], [0.0, 90.0, 3.0], [60.0, 60.0, 0.0]]),
        vel=np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, 5.0], [0.0, 0.0, 0.0]]),
        swarm=np.array([0, 1, 2, 3], dtype=np.int64),
        goal=np.array([[-1000.0, 0.0, 0.0], [1040.0, 5.0, 0.0], [0.0, 90.0, -1000.0], [60.0, 60.0, 0.0]]),
        fixed_wing=np.array([True, False, True, False]),
    )
    ref, got = both(fleet, np.arange(4, dtype=np.int64), np.zeros((4, 4), dtype=bool), p)
    assert np.array_equal(ref.vel, got.vel)  # type: ignore[attr-defined]
    assert np.array_equal(ref.latched, got.latched)  # type: ignore[attr-defined]


@pytest.mark.parametrize("variant", ["paper", "vo", "vo_exclusive", "tau_c", "vo_mate_free", "vo_mate_hull"])
def test_one_focal_equals_all_focal_on_the_compiled_path(variant: str) -> None:
    p = Params().with_overrides(VARIANTS[variant], source="test")
    rng = np.random.default_rng(5)
    fleet = random_fleet(rng, "mixed")
    n = len(fleet.pos)
    latch = rng.random((n, n)) < 0.3
    pi, pj = dense_pairs(n, np.arange(n, dtype=np.int64))
    every = compiled.compiled_decide(fleet, np.arange(n, dtype=np.int64), pi, pj, latch[pi, pj], p)
    for i in range(n):
        ii, jj = dense_pairs(n, np.array([i], dtype=np.int64))
        one = compiled.compiled_decide(fleet, np.array([i], dtype=np.int64), ii, jj, latch[ii, jj], p)
        assert np.array_equal(one.vel[0], every.vel[i])
        assert np.array_equal(one.latched, every.latched[pi == i])


def turned_back(fleet: Fleet) -> Fleet:
    """`fleet` with every swarm's end point mirrored through the swarm's centroid: each UAV wants to
    turn about 180°, longer than vo's mate horizon (5 s at ω_max = 0.5 rad/s)."""
    goal = fleet.goal.copy()
    for s in np.unique(fleet.swarm):
        mine = fleet.swarm == s
        goal[mine] = 2.0 * fleet.pos[mine].mean(axis=0) - fleet.goal[mine]
    return Fleet(fleet.pos, fleet.vel, fleet.swarm, goal, fleet.fixed_wing)


def apart(fleet: Fleet, first: int) -> Fleet:
    """`fleet` with swarm s ≥ `first` moved (s − first + 1) km along x: those swarms fly alone."""
    step = np.where(fleet.swarm >= first, fleet.swarm - first + 1, 0) * 1000.0
    shift = step[:, None] * np.array([[1.0, 0.0, 0.0]])
    return Fleet(fleet.pos + shift, fleet.vel, fleet.swarm, fleet.goal + shift, fleet.fixed_wing)


@pytest.mark.parametrize("variant", sorted(MATE_GUARDED))
def test_the_mate_guard_of_swarms_turning_back_equals_the_reference(variant: str) -> None:
    # turns longer than the mate horizon (the mate miss caps the turn time at it), together and with
    # every swarm alone (then only the mate test of mate_free makes a UAV choose)
    p = Params().with_overrides(VARIANTS[variant], source="test")
    rng = np.random.default_rng([sorted(MATE_GUARDED).index(variant), 31])
    changed = 0
    for _ in range(10):
        for types in TYPES:
            together = turned_back(random_fleet(rng, types))
            for fleet in (together, apart(together, 0)):
                n = len(fleet.pos)
                latch = rng.random((n, n)) < 0.3
                ref, got = both(fleet, np.arange(n, dtype=np.int64), latch, p)
                assert np.array_equal(ref.vel, got.vel), np.abs(ref.vel - got.vel).max()  # type: ignore[attr-defined]
                assert np.array_equal(ref.latched, got.latched)  # type: ignore[attr-defined]
                changed += guard_changed(fleet, latch, p)
    assert changed > 0


def _same(a: Trajectory, b: Trajectory) -> bool:
    return (
        np.array_equal(a.position, b.position, equal_nan=True)
        and np.array_equal(a.velocity, b.velocity, equal_nan=True)
        and a.arrival_time == b.arrival_time
    )


MATE_OFF = {"rule": "vo", "k_mate": 0.0}
MATE_ON = {"rule": "vo", "k_mate": 1.5, "mate_free": True}
RULES: dict[str, object] = {"paper": "paper", "vo_mate_off": MATE_OFF, "vo_mate_on": MATE_ON}
"""Whole-run rules: the paper rule, vo without and with its mate guard."""


def _scene(rule: object, n: int = 80, comm: CommParams | None = None) -> Scenario:
    sc = grid_scene(n, quadrotor_every=3, seed=2)
    sc = sc.with_params(sc.params.with_overrides({"t_max": 15.0, "avoidance": rule}, source="test"))
    if comm is not None:
        sc = sc.with_comm(comm, 7)
    return sc


@pytest.mark.parametrize("rule", sorted(RULES))
def test_engine_runs_are_bit_equal_on_both_paths(rule: str) -> None:
    sc = _scene(RULES[rule])
    ref = simulate(sc, path="numpy")
    assert _same(ref, simulate(sc, path="compiled"))
    assert _same(ref, simulate(sc, path="compiled", neighbours="dense"))
    if rule == "vo_mate_on":  # the guard flies another run
        assert not _same(ref, simulate(_scene(MATE_OFF), path="compiled"))


@pytest.mark.parametrize("rule", ["vo_mate_off", "vo_mate_on"])
def test_engine_runs_under_imperfect_links_are_bit_equal_on_both_paths(rule: str) -> None:
    comm = CommParams(delay=0.2, loss=0.1, noise=0.5)
    sc = _scene(RULES[rule], 24, comm)
    ref = simulate(sc, path="numpy")
    assert _same(ref, simulate(sc, path="compiled"))
    if rule == "vo_mate_on":
        assert not _same(ref, simulate(_scene(MATE_OFF, 24, comm), path="compiled"))


def test_batched_runs_equal_the_engine_on_the_compiled_path(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = _scene("paper", 20)
    heavier = sc.params.with_overrides({"w1": 1.3, "k": 9.0}, source="test")
    monkeypatch.setenv(compiled.ENV, "compiled")
    got = run_blocks([(sc, sc.params), (sc, heavier)])
    monkeypatch.setenv(compiled.ENV, "numpy")
    assert _same(got[0], simulate(sc))
    assert _same(got[1], simulate(sc.with_params(heavier)))


def test_stacked_multi_step_runs_equal_the_numpy_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled stack flies the steps between arrival checks and block ends in one call
    (`compiled.run_stack_steps`); across arrivals and a block end it equals the per-step NumPy path."""
    from zenswarm.optimize import batch
    from zenswarm.optimize.scenes import capped, make_scene

    multi = make_scene(11, "multi", 1).scenario  # 3 swarms, CPA threats, arrivals at 67-71 s
    short = capped(make_scene(11, "multi", 0), 40.0).scenario  # ends at t_max while the others fly
    base = Params().with_overrides({"avoidance": "paper"}, source="test")
    blocks = [
        (multi, base),
        (short, base),
        (multi, base.with_overrides({"w1": 1.3, "k": 9.0, "avoidance": {"k_cpa": 60.0}}, source="test")),
    ]
    calls: list[int] = []
    real = batch.run_stack_steps

    def counted(*args: object, **kw: float) -> object:
        calls.append(len(args[-2]))  # type: ignore[arg-type]
        return real(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(batch, "run_stack_steps", counted)
    monkeypatch.setattr(batch, "_samples", lambda steps, rows: np.full((steps, rows, 3), 7.0))  # unread: 7
    monkeypatch.setenv(compiled.ENV, "compiled")
    stats = batch.BatchStats()
    got = run_blocks(blocks, stats)
    monkeypatch.setenv(compiled.ENV, "numpy")
    ref = run_blocks(blocks)
    assert sum(calls) == stats.calls and len(calls) < stats.calls / 10  # several steps per call
    assert all(len([t for t in tr.arrival_time.values() if t is not None]) == 3 for tr in (got[0], got[2]))
    assert got[1].steps == 400
    for a, b in zip(got, ref, strict=True):
        assert _same(a, b)
    alone = [simulate(sc.with_params(q.with_overrides({"t_max": sc.params.t_max}))) for sc, q in blocks]
    for a, b in zip(got, alone, strict=True):
        assert np.array_equal(a.position, b.position, equal_nan=True)
    monkeypatch.setenv(compiled.ENV, "compiled")
    monkeypatch.setattr(batch, "BUFFER_AGENT_STEPS", 500)  # a compacted stack: calls of a few steps
    for a, b in zip(run_blocks(blocks), ref, strict=True):
        assert _same(a, b)


@pytest.mark.parametrize("skin", [None, 0.5, 20.0])
@pytest.mark.parametrize("rule", sorted(RULES))
def test_stack_steps_carry_latches_across_calls(rule: str, skin: float | None) -> None:
    """`compiled.run_stack_steps` in calls of uneven length, per-row gains, equals NumPy `decide`
    per step on every pair; so do its Verlet lists (`skin`: the pairs within reach + skin, rebuilt
    after a UAV has flown skin / 2), across pairs that come into and leave the interaction range."""
    sc = _scene(RULES[rule], 40)
    p, f = sc.params, sc.fleet()
    n = len(f.pos)
    pi, pj = dense_pairs(n, np.arange(n, dtype=np.int64))
    rng = np.random.default_rng(3)
    w = np.array([[p.w1], [p.w2], [p.w3], [p.w4]]) * rng.uniform(0.5, 2.0, (4, n))
    gains = Gains(
        w=w,
        k=p.k * rng.uniform(0.5, 2.0, n),
        rule={n_: np.full(n, v) for n_, v in p.rule.gains(p.avoidance, p).items()},
    )
    latched0 = rng.uniform(size=len(pi)) < 0.5  # latches of far pairs too, which `decide` clears
    pos, vel, latched = f.pos.copy(), f.vel.copy(), latched0.copy()
    static = (f.swarm, f.goal, f.fixed_wing)
    ref_pos, ref_latched = [], []
    for _ in range(120):
        d = decide(Fleet(pos, vel, *static), np.arange(n, dtype=np.int64), pi, pj, latched, p, gains)
        latched, vel = d.latched, d.vel
        pos = pos + vel * p.dt
        ref_pos.append(pos)
        ref_latched.append(latched)
    pos, vel, latched = f.pos.copy(), f.vel.copy(), latched0.copy()
    done, carried = 0, 0
    for k in (7, 1, 30, 13, 40, 29):
        out_p, out_v = np.empty((k, n, 3)), np.empty((k, n, 3))
        if skin is None:
            latched = compiled.run_stack_steps(pos, vel, static, (pi, pj), latched, p, gains, out_p, out_v)
        else:
            reach = pair_reach(p)
            latched = compiled.run_stack_steps(
                pos, vel, static, (pi, pj), latched, p, gains, out_p, out_v, reach=reach, skin=skin
            )
        assert np.array_equal(out_p, np.array(ref_pos[done : done + k]))
        assert np.array_equal(latched, ref_latched[done + k - 1])
        assert np.array_equal(pos, out_p[-1]) and np.array_equal(vel, out_v[-1])
        done += k
        carried += int(latched.sum())
    assert done == 120 and carried > 0  # latches were set at call boundaries
    near = [_within(x, pi, pj, interaction_range(p)) for x in (f.pos, ref_pos[-1])]
    assert (near[0] & ~near[1]).any() and (near[1] & ~near[0]).any()  # pairs left and entered reach


def _within(pos: np.ndarray, pi: np.ndarray, pj: np.ndarray, r: float) -> np.ndarray:
    return np.asarray(np.sqrt(((pos[pj] - pos[pi]) ** 2).sum(axis=1)) <= r)


NUMPY_ONLY = {
    "vo_boost": {"avoidance": {"rule": "vo", "k_boost": 20.0, "k_mate": 0.0}},
    "vo_boost_mate_guard": {"avoidance": {"rule": "vo", "k_boost": 20.0, "k_mate": 1.5, "mate_free": True}},
}
"""vo's option that only the NumPy reference implements (the boost, step 9): the compiled step
refuses it, with or without the mate guard."""


@pytest.mark.parametrize("variant", sorted(NUMPY_ONLY))
def test_numpy_only_options_fly_the_reference_on_every_path(variant: str) -> None:
    p = Params().with_overrides(NUMPY_ONLY[variant], source="test")
    assert not compiled.supports(p)
    rng = np.random.default_rng([sorted(NUMPY_ONLY).index(variant), 23])
    fleet = random_fleet(rng, "mixed")
    n = len(fleet.pos)
    focal = np.arange(n, dtype=np.int64)
    pi, pj = dense_pairs(n, focal)
    lat = (rng.random((n, n)) < 0.3)[pi, pj]
    ref = decide(fleet, focal, pi, pj, lat, p)
    got = compiled.decide(fleet, focal, pi, pj, lat, p, path="compiled")
    assert np.array_equal(ref.vel, got.vel) and np.array_equal(ref.latched, got.latched)


def test_the_switch_selects_the_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(compiled.ENV, "numpy")
    assert compiled.default_path() == "numpy"
    monkeypatch.setenv(compiled.ENV, "compiled")
    assert compiled.default_path() == "compiled"
    monkeypatch.setenv(compiled.ENV, "fortran")
    with pytest.raises(ValueError, match="ZENSWARM_ENGINE"):
        compiled.default_path()


@pytest.mark.parametrize(("rule", "lag"), [("paper", 0.0), ("vo", 1.0)])
def test_uav_logic_equals_the_compiled_engine(rule: str, lag: float, monkeypatch: pytest.MonkeyPatch) -> None:
    # a UAV process flies NumPy where it is bit-equal, the compiled step under a command lag
    from zenswarm.agents.memory import fly_in_memory

    monkeypatch.delenv(compiled.ENV, raising=False)
    sc = grid_scene(12, swarm_size=6, quadrotor_every=2, seed=1)
    sc = sc.with_params(
        sc.params.with_overrides({"t_max": 8.0, "avoidance": rule, "tau_c": lag}, source="test")
    )
    assert compiled.agent_path(sc.params) == ("compiled" if lag else "numpy")
    engine = simulate(sc)
    assert np.array_equal(fly_in_memory(sc), engine.position, equal_nan=True)


@pytest.mark.parametrize(
    "processes", [compiled.COMPILED_AGENT_PROCESSES, compiled.COMPILED_AGENT_PROCESSES + 1]
)
def test_uav_logic_step_by_process_count_equals_the_engine(
    processes: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a run of few UAV processes flies the compiled step in each, a larger one NumPy: both equal the engine
    from zenswarm.agents.logic import UavLogic
    from zenswarm.agents.memory import fly_in_memory

    monkeypatch.delenv(compiled.ENV, raising=False)
    monkeypatch.setattr(compiled, "COMPILED_AGENT_MIN_STEPS", 1)  # (a short run stands for a long one)
    sc = grid_scene(12, swarm_size=6, quadrotor_every=2, seed=2)
    sc = sc.with_params(sc.params.with_overrides({"t_max": 8.0}, source="test"))
    few = processes <= compiled.COMPILED_AGENT_PROCESSES
    logic = UavLogic(sc.uavs[0], sc.params, "r", processes=processes)
    assert logic.path == ("compiled" if few else "numpy")
    logic.warm()
    assert logic.decisions == 0
    assert np.array_equal(fly_in_memory(sc, processes=processes), simulate(sc).position, equal_nan=True)


@pytest.mark.parametrize("t_max", [100.0, 600.0])
def test_uav_processes_fly_the_compiled_step_only_in_runs_long_enough_to_pay_for_it(
    t_max: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    # loading numba costs a UAV process ≈ 1.1 CPU s: a paper-sized run (1549 steps) flies NumPy
    monkeypatch.delenv(compiled.ENV, raising=False)
    p = grid_scene(12, swarm_size=6, seed=2).params.with_overrides({"t_max": t_max}, source="test")
    long = p.max_steps >= compiled.COMPILED_AGENT_MIN_STEPS
    assert long == (t_max == 600.0)
    want = compiled.default_path() if long else "numpy"
    assert compiled.agent_path(p, processes=9) == want
    assert compiled.agent_path(p.with_overrides({"tau_c": 1.0}, source="test"), processes=9) == (
        compiled.default_path()
    )  # a command lag flies the compiled step whatever the length, as the engine does


def test_agents_sharing_a_process_share_its_numba_start_up(monkeypatch: pytest.MonkeyPatch) -> None:
    # 100 UAVs of a 1000-step run: alone in their processes too short to pay for numba (and too
    # many processes), ten to a process (`launch --per-process 10`) long enough
    monkeypatch.delenv(compiled.ENV, raising=False)
    p = grid_scene(12, swarm_size=6, seed=2).params.with_overrides({"t_max": 100.0}, source="test")
    assert p.max_steps < compiled.COMPILED_AGENT_MIN_STEPS <= 10 * p.max_steps
    assert compiled.agent_path(p, processes=10, uavs=100) == compiled.default_path()
    assert compiled.agent_path(p, processes=30, uavs=30) == "numpy"
    assert compiled.agent_path(p, processes=100, uavs=100) == "numpy"


def test_a_short_run_flies_numpy_without_loading_numba() -> None:
    code = (
        "import sys; from zenswarm.engine import Engine; from zenswarm.scenario import load_scenario;"
        "from zenswarm.compiled import engine_path;"
        f"e = Engine(load_scenario({str(SCENARIOS / 'paper-4.toml')!r}));"
        "p = e.params.with_overrides({'tau_c': 1.0}, source='test');"
        "print(e.path, 'numba' in sys.modules, engine_path(9, 2500, p), engine_path(1000, 2500, e.params))"
    )
    env = {k: v for k, v in os.environ.items() if k != compiled.ENV}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    want = "compiled" if compiled.available() else "numpy"
    assert out.stdout.split() == ["numpy", "False", want, want]


# -- the vo grid by bands of base cost (kernels._vo): ties, flat costs and no penalty choose alike

BAND_EDGES: dict[str, dict[str, object]] = {
    "flat_costs": {"w_dev": 0.0, "w_smooth": 0.0, "w_port": 0.0, "w_pitch": 0.0},  # all bases 0
    "no_penalty": {"w_unsafe": 0.0, "k_unsafe": 0.0},  # totals are the bases
    "flat_penalty": {"k_unsafe": 0.0, "w_dev": 0.0, "w_smooth": 0.0},  # unsafe ones tie at w_unsafe
    "wide_grid": {"yaw_count": 24, "pitch_count": 6, "b_on": 40.0, "b_off": 60.0},
    "one_candidate": {"yaw_count": 0, "pitch_count": 0},
}


@pytest.mark.parametrize("edge", sorted(BAND_EDGES))
@pytest.mark.parametrize("types", TYPES)
def test_the_vo_grid_by_bands_chooses_as_the_reference(edge: str, types: str) -> None:
    p = Params().with_overrides({"avoidance": {"rule": "vo", **BAND_EDGES[edge]}}, source="test")
    rng = np.random.default_rng([sorted(BAND_EDGES).index(edge), TYPES.index(types), 23])
    threats = 0
    for _ in range(6):
        fleet = random_fleet(rng, types)
        n = len(fleet.pos)
        ref, got = both(fleet, np.arange(n, dtype=np.int64), rng.random((n, n)) < 0.3, p)
        assert np.array_equal(ref.vel, got.vel), np.abs(ref.vel - got.vel).max()  # type: ignore[attr-defined]
        assert np.array_equal(ref.latched, got.latched)  # type: ignore[attr-defined]
        threats += int(ref.threats.sum())  # type: ignore[attr-defined]
    assert threats > 0


@pytest.mark.parametrize("rule", sorted(set(RULES) - {"paper"}))
def test_a_nan_velocity_decides_as_the_reference(rule: str) -> None:
    p = Params().with_overrides({"avoidance": RULES[rule]}, source="test")
    fleet = random_fleet(np.random.default_rng(9), "mixed")
    fleet.vel[2] = np.nan
    n = len(fleet.pos)
    with np.errstate(invalid="ignore"):
        ref, got = both(fleet, np.arange(n, dtype=np.int64), np.ones((n, n), dtype=bool), p)
    assert np.array_equal(ref.vel, got.vel, equal_nan=True)  # type: ignore[attr-defined]
    assert np.array_equal(ref.latched, got.latched)  # type: ignore[attr-defined]


def test_a_mates_nan_velocity_beyond_the_flocking_range_decides_as_the_reference() -> None:
    # a mate within mate_radius but beyond D_safe1 (80 m) leaves the flocking terms finite; its NaN
    # velocity makes every candidate's mate shortfall NaN, and the reference's argmin takes the first
    p = Params().with_overrides({"avoidance": {**MATE_ON, "mate_radius": 150.0}}, source="test")
    fleet = random_fleet(np.random.default_rng(9), "mixed")
    fleet.vel[2] = np.nan
    fleet.pos[2] += [0.0, 100.0, 0.0]  # 97-104 m from its mates but one
    n = len(fleet.pos)
    latch = np.ones((n, n), dtype=bool)
    with np.errstate(invalid="ignore"):
        ref, got = both(fleet, np.arange(n, dtype=np.int64), latch, p)
        assert guard_changed(fleet, latch, p) > 0
    assert np.array_equal(ref.vel, got.vel, equal_nan=True)  # type: ignore[attr-defined]
    assert np.isfinite(ref.vel[0]).all()  # type: ignore[attr-defined]  (a mate of uav 2, choosing)


def test_negative_penalty_weights_take_the_reference_scan() -> None:
    # outside the parameters' bounds (a penalty < 0 breaks the bands' bound): every candidate is
    # computed and scanned as the reference does
    p = Params().with_overrides({"avoidance": "vo"}, source="test")
    q = msgspec.structs.replace(p.avoidance, w_unsafe=-1.0, k_unsafe=-3.0)
    p = msgspec.structs.replace(p, avoidance=q)
    rng = np.random.default_rng(11)
    threats = 0
    for _ in range(4):
        fleet = random_fleet(rng, "mixed")
        n = len(fleet.pos)
        ref, got = both(fleet, np.arange(n, dtype=np.int64), rng.random((n, n)) < 0.3, p)
        assert np.array_equal(ref.vel, got.vel)  # type: ignore[attr-defined]
        threats += int(ref.threats.sum())  # type: ignore[attr-defined]
    assert threats > 0


def test_the_mate_guard_of_uavs_without_another_swarm_in_range_equals_the_reference() -> None:
    """mate_free: UAVs that choose only for a mate, with no other-swarm UAV within D_safe2 (their
    joint miss is +inf), beside UAVs with threats in the same call, and alone."""
    p = Params().with_overrides({"avoidance": MATE_ON}, source="test")
    rng = np.random.default_rng(29)
    changed = 0
    alone = 0
    for _ in range(6):
        fleet = apart(random_fleet(rng, "mixed"), 2)  # swarms 0 and 1 together, 2 and 3 alone
        n = len(fleet.pos)
        latch = rng.random((n, n)) < 0.3
        for focal in (np.arange(n, dtype=np.int64), np.flatnonzero(fleet.swarm >= 2)):
            pi, pj = dense_pairs(n, focal)
            ref = decide(fleet, focal, pi, pj, latch[pi, pj], p)
            got = compiled.compiled_decide(fleet, focal, pi, pj, latch[pi, pj], p)
            assert np.array_equal(ref.vel, got.vel) and np.array_equal(ref.latched, got.latched)
            assert np.array_equal(ref.threats, got.threats)
        off = decide(fleet, focal, pi, pj, latch[pi, pj], guard_off(p))
        alone += int((ref.vel != off.vel).any(axis=1).sum())  # the lone swarms' members, choosing for a mate
        changed += guard_changed(fleet, latch, p)
    assert alone > 0 and changed > alone


def test_the_compiled_step_supports_the_mate_guard_but_not_the_boost() -> None:
    def p(**q: object) -> Params:
        return Params().with_overrides({"avoidance": {"rule": "vo", **q}}, source="test")

    assert compiled.supports(p(k_mate=1.5, mate_free=True)) and compiled.supports(p(k_mate=0.0))
    assert not compiled.supports(p(k_boost=20.0))
    endless = msgspec.structs.replace(p().avoidance, k_mate=math.inf)  # (outside the bounds)
    assert not compiled.supports(msgspec.structs.replace(p(), avoidance=endless))
