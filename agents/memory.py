"""Every UAV's decision logic in one process, with messages delivered in memory.

The in-memory twin of a lockstep launch: the same `UavLogic` objects that the UAV processes run,
fed the same messages in the same order, without a bus. It is for unit tests of the agent logic
and for `zenswarm.conformance`; the proof that the distributed system works is a real launch.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from zenswarm.agents.logic import UavLogic
from zenswarm.agents.table import TickStates
from zenswarm.cells import Interest, cell_of
from zenswarm.messages import SCHEMA_VERSION, Left, Mode, Start, Tick, UavState
from zenswarm.model import canonical_order
from zenswarm.scenario import Scenario

RUN = "in-memory"


def fly_in_memory(
    scenario: Scenario,
    mode: Mode = "lockstep",
    lose: dict[str, int] | None = None,
    interest: Callable[[], Interest] | None = None,
    processes: int | None = None,
    table: bool = False,
) -> np.ndarray:
    """Every UAV's logic, messages delivered in memory; returns positions (T, N, 3) [m].
    `processes` stands for the number of UAV processes of a real run (it picks the step).

    In `mode` "lockstep" the result equals the engine's bit for bit, also under the scenario's
    link conditions (`scenario.comm`, seeded by `scenario.comm_seed`). `lose` maps UAV ids to the
    tick L at which they vanish (as the clock's `Lost`): no state from L on.

    `interest` (a factory: one `Interest` per UAV) delivers spatially (`zenswarm.cells`): a UAV
    gets a state only if its cell was subscribed both before and after the UAV re-subscribed at
    its own new position (what a real router guarantees whatever the race), and the ticks carry
    the per-cell counts.

    `table` (a range-limited link): the UAVs decide lockstep ticks from one table of every state,
    as the agents of a `launch --session per-process` process do (`zenswarm.agents.table`).
    """
    lose = lose or {}
    p = scenario.params
    ids = scenario.ids
    comm, seed = scenario.comm, scenario.comm_seed
    logics = {
        u.id: UavLogic(u, p, RUN, comm, seed, ids, None if interest is None else interest(), processes)
        for u in scenario.uavs
    }
    size = None if interest is None else interest().size  # (the cell side: every UAV's the same)
    shared = None
    if table:
        kinds = {u.id: (u.swarm, u.uav_type) for u in scenario.uavs}
        shared = TickStates([ids[n] for n in canonical_order(ids)], kinds, size)
        for lg in logics.values():
            lg.share(shared)
    before: dict[str, frozenset[str]] = {}  # each UAV's subscribed cells before its last update
    for lg in logics.values():
        if lg.interest is not None:
            lg.interest.update(lg.me.position[0], lg.me.position[1])
            before[lg.me.id] = lg.interest.cells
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
        cells: dict[str, int] = {}
        for s in current.values():
            cell = "" if size is None else cell_of(s.pos[0], s.pos[1], size)
            cells[cell] = cells.get(cell, 0) + 1
            if shared is not None:
                shared.add(s)
                continue
            for i, lg in logics.items():
                if i != s.sender and (lg.interest is None or cell in before[i] & lg.interest.cells):
                    lg.peer_state(s)
        tick = Tick(
            v=SCHEMA_VERSION,
            run_id=RUN,
            sender="clock",
            seq=k,
            tick=k + 1,
            t=(k + 1) * p.dt,
            mode=mode,
            n_states=len(current),
            cells=cells,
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
                if lg.interest is not None:
                    before[i] = lg.interest.cells
                    lg.interest.update(out.pos[0], out.pos[1])
        for i in left:  # Left messages arrive after the peers decided, or before: both must work
            del logics[i]
            for lg in logics.values():
                lg.peer_gone(i, k + 1)
        current = nxt
        if nxt:
            k += 1
    return pos[: k + 1]
