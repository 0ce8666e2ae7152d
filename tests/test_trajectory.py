"""`Trajectory.of`: the one builder of a run's `Trajectory` from its scenario."""

from __future__ import annotations

import numpy as np

from tests.helpers import PAPER
from zenswarm.scenario import load_scenario
from zenswarm.trajectory import Trajectory


def test_of_takes_the_uav_facts_from_the_scenario_and_t_from_the_rows() -> None:
    sc = load_scenario(PAPER[3])
    p = sc.params.with_overrides({"dt": 0.5}, source="test")
    n = len(sc.uavs)
    pos = np.zeros((4, n, 3))
    tr = Trajectory.of(sc, engine="e", params=p, position=pos, velocity=pos + 1.0, arrival_time={"A": 1.5})
    assert (tr.scenario, tr.engine, tr.params, tr.arrival_time) == (sc.name, "e", p, {"A": 1.5})
    assert tr.t.tolist() == [0.0, 0.5, 1.0, 1.5] and tr.steps == 3
    assert tr.ids == [u.id for u in sc.uavs] == sc.ids
    assert tr.swarm == [u.swarm for u in sc.uavs]
    assert tr.uav_type == [u.uav_type for u in sc.uavs]
    assert tr.target.shape == (n, 3) and tr.target.dtype == np.float64
    assert tr.target.tolist() == [list(u.target) for u in sc.uavs]
    assert tr.position is pos  # the arrays are taken as given
