"""The step count of a run: one definition (`zenswarm.params.steps_of`), the same in every runtime.

A run that does not end early stops at the first step k with k·dt ≥ t_max, also when t_max is not a
multiple of dt: the engine, the batched engine, the in-memory agents, the clock and `zenswarm
simulate` all fly that many steps (a lockstep launch: tests/test_distributed.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers import SCENARIOS, with_t_max
from zenswarm.agents.memory import fly_in_memory
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.cli import main
from zenswarm.engine import Engine, simulate
from zenswarm.optimize.batch import run_batch
from zenswarm.params import Params, steps_of
from zenswarm.scenario import load_scenario
from zenswarm.sim_clock.clock import Advance, Finish, Lockstep
from zenswarm.sim_clock.service import ClockConfig

OFF_GRID = [0.25, 0.24, 0.35, 12.34]
"""Run lengths that are not a multiple of dt = 0.1 s (0.25 s: `round` gives 2 steps, the engine 3)."""


def first_step_reaching(t_max: float, dt: float) -> int:
    """The oracle: count up until k·dt ≥ t_max (to within 1e-9 s), as `Engine.done` always did."""
    k = 0
    while k * dt < t_max - 1e-9:
        k += 1
    return k


@pytest.mark.parametrize("dt", [0.1, 0.05, 0.3, 1.0])
def test_steps_of_is_the_first_step_that_reaches_t_max(dt: float) -> None:
    for t_max in [*OFF_GRID, 0.1, 0.3, 1.0, 2.5, 20.0, 120.0, 250.0, 0.1 * 3, 1e-3]:
        assert steps_of(t_max, dt) == first_step_reaching(t_max, dt), (t_max, dt)
    assert steps_of(250.0, 0.1) == 2500  # the paper scenarios (2500 · 0.1 = 250.00000000000003)
    assert steps_of(0.25, 0.1) == 3
    assert Params(t_max=0.25, dt=0.1).max_steps == 3


def _off_grid(t_max: float, tmp_path: Path) -> Path:
    return with_t_max(SCENARIOS / "t1.toml", t_max, tmp_path)


@pytest.mark.parametrize("t_max", OFF_GRID)
def test_the_engine_stops_at_the_step_count_of_its_params(t_max: float, tmp_path: Path) -> None:
    sc = load_scenario(_off_grid(t_max, tmp_path))
    engine = Engine(sc)
    while not engine.done:
        engine.step()
    assert engine.step_count == sc.params.max_steps == first_step_reaching(t_max, 0.1)


def test_simulate_of_a_run_off_the_step_grid_succeeds(tmp_path: Path) -> None:
    """`zenswarm simulate` with t_max = 0.25 s, dt = 0.1 s raised IndexError (room for 2 steps, 3 flown)."""
    path = _off_grid(0.25, tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", str(path), "--out", str(out), "--no-plots"]) == 0
    traj = read_trajectory(out / "trajectory.npz")
    assert traj.steps == 3
    assert traj.t[-1] == 3 * 0.1
    assert not np.isnan(traj.position).any()  # nobody arrived: every row is a flown step


@pytest.mark.parametrize("t_max", OFF_GRID)
def test_engine_batch_agents_and_clock_fly_the_same_steps(t_max: float, tmp_path: Path) -> None:
    sc = load_scenario(_off_grid(t_max, tmp_path))
    expected = simulate(sc)
    assert expected.steps == sc.params.max_steps
    (batched,) = run_batch([sc], sc.params)
    assert np.array_equal(batched.t, expected.t)
    assert np.array_equal(batched.position, expected.position, equal_nan=True)
    assert np.array_equal(fly_in_memory(sc), expected.position, equal_nan=True)

    p = sc.params
    cfg = ClockConfig(run_id="r", connect="tcp/127.0.0.1:1", uav_ids=sc.ids, dt=p.dt, t_max=p.t_max)
    clock = Lockstep(sc.ids, cfg.total)
    ticks = 0
    while True:
        for u in sc.ids:
            clock.on_state(u, clock.tick)
        action = clock.poll()
        if isinstance(action, Finish):
            break
        assert isinstance(action, Advance)
        ticks = action.tick
    assert action == Finish(expected.steps, "t_max")
    assert ticks == expected.steps
