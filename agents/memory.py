"""Every UAV's decision logic in one process, with messages delivered in memory.

The in-memory twin of a lockstep launch: the same `UavLogic` objects that the UAV processes run,
fed the same messages in the same order, without a bus. It is for unit tests of the agent logic
and for `zenswarm.conformance`; the proof that the distributed system works is a real launch.
"""

from __future__ import annotations

import numpy as np

from zenswarm.agents.logic import UavLogic
from zenswarm.messages import SCHEMA_VERSION, Left, Mode, Start, Tick, UavState
from zenswarm.scenario import Scenario

RUN = "in-memory"


def fly_in_memory(
    scenario: Scenario, mode: Mode = "lockstep", lose: dict[str, int] | None = None
) -> np.ndarray:
    """Every UAV's logic, messages delivered in memory; returns positions (T, N, 3) [m].

    In `mode` "lockstep" the result equals the engine's bit for bit, also under the scenario's
    link conditions (`scenario.comm`, seeded by `scenario.comm_seed`). `lose` maps UAV ids to the
    tick L at which they vanish (as the clock's `Lost`): no state from L on.
    """
    lose = lose or {}
    p = scenario.params
    ids = scenario.ids
    comm, seed = scenario.comm, scenario.comm_seed
    logics = {u.id: UavLogic(u, p, RUN, comm, seed, ids) for u in scenario.uavs}
    start = Start(
        v=SCHEMA_VERSION,
        run_id=RUN,
        sender="clock",
        seq=0,
        tick=0,
        t=0.0,
        mode=mode,
        dt=p.dt,
        t_max=p.t_max,
        uavs=ids,
        period=0.01,
    )
    current = {i: lg.start(start) for i, lg in logics.items()}
    total = p.max_steps
    pos = np.full((total + 1, len(ids), 3), np.nan)
    pos[0] = [u.position for u in scenario.uavs]
    k = 0
    while current and k < total:
        for i in [i for i, at in lose.items() if at == k + 1 and i in logics]:
            del logics[i]
            for lg in logics.values():
                lg.peer_gone(i, k + 1)
        for s in current.values():
            for i, lg in logics.items():
                lg.peer_state(s) if i != s.sender else None
        tick = Tick(
            v=SCHEMA_VERSION,
            run_id=RUN,
            sender="clock",
            seq=k,
            tick=k + 1,
            t=(k + 1) * p.dt,
            mode=mode,
            n_states=len(current),
        )
        nxt: dict[str, UavState] = {}
        left: list[str] = []
        for i, lg in logics.items():
            assert lg.ready(tick)
            out = lg.step(tick)
            if isinstance(out, Left):
                assert out.reason == "arrived"
                assert out.tick == k + 1
                left.append(i)
            else:
                nxt[i] = out
                pos[k + 1, ids.index(i)] = out.pos
        for i in left:  # Left messages arrive after the peers decided, or before: both must work
            del logics[i]
            for lg in logics.values():
                lg.peer_gone(i, k + 1)
        current = nxt
        if nxt:
            k += 1
    return pos[: k + 1]
