"""The peer states of a process's agents as arrays: lockstep under a range-limited link.

Under a link where only the range decides a message's fate (`CommReceiver.exact`), the lockstep
decision of tick k+1 uses per peer the freshest state delivered: its tick-k state if it was within
`range` of us at tick k, else an older one until it times out. `CommReceiver` works that out per
message; K agents in one process (`launch --session per-process`) repeat it K times for every state
they hear. Here the process files each accepted state once, as a row of its tick's table
(`TickStates`), and each agent keeps what it holds as arrays over the run's UAVs (`HeldStates`), so
the range test, the timeout and the canonical order are array operations, with `CommReceiver`'s
arithmetic and so the same views (`tests/test_agent_table.py`).

An agent reads its tick-k rows by the range test alone. The rows the process holds for its
siblings' cells are beyond the agent's range (`zenswarm.cells`: its cells cover its range), so the
test leaves it exactly the states of its own cells that the link delivers.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from zenswarm.comm import CommParams, predicted_position, timed_out
from zenswarm.messages import FUTURE_TICKS, UavState

ROW = 9
"""A row: pos (3) [m], vel (3) [m/s], goal (3) [m], in the world frame."""
KEEP_TICKS = FUTURE_TICKS + 3
"""Ticks of rows kept, counted back from the newest. Lockstep agents read the tick before the
clock's newest, and no honest state is ahead of the clock's tick; one that claims a tick up to
`FUTURE_TICKS` ahead (what an `Inbox` accepts) must not push out the rows still to be read."""
NEVER = np.iinfo(np.int64).max


class TickRows:
    """The states of one tick: `n` rows (`rank`: the sender's place in the canonical order;
    `data`: its row), one per sender, and how many lie in each cell (`cells`, spatial interest)."""

    def __init__(self, capacity: int, size: float | None) -> None:
        self.n = 0
        self.rank: NDArray[np.int64] = np.empty(capacity, dtype=np.int64)
        self.data: NDArray[np.float64] = np.empty((capacity, ROW), dtype=np.float64)
        self.pos: NDArray[np.float64] = np.empty(
            (3, capacity), dtype=np.float64
        )  # x, y, z rows (range tests)
        self.row_of: dict[int, int] = {}  # rank -> row
        self.cells: Counter[tuple[int, int]] = Counter()
        self.cell: list[tuple[int, int]] = []  # per row
        self._size = size

    def add(self, rank: int, s: UavState) -> None:
        """File `s` (a later state of the same sender and tick replaces the earlier one)."""
        size = self._size
        cell = (0, 0) if size is None else (math.floor(s.pos[0] / size), math.floor(s.pos[1] / size))
        row = self.row_of.get(rank)
        if row is None:
            row = self.row_of[rank] = self.n
            self.n += 1
            self.cell.append(cell)
        else:
            self.cells[self.cell[row]] -= 1
            self.cell[row] = cell
        self.cells[cell] += 1
        self.rank[row] = rank
        self.data[row] = s.pos + s.vel + s.goal
        self.pos[:, row] = s.pos


class TickStates:
    """The states a process's session accepted, by tick (the newest `KEEP_TICKS` ticks).

    `ids`: the run's UAV ids in canonical order (a row's rank is its place there), `kinds` their
    (swarm label, UAV type); `size`: the cell side of spatial interest [m] (None: all-to-all).
    Per rank, `label` is the swarm's place among the sorted labels and `fixed_wing` the type."""

    def __init__(self, ids: Sequence[str], kinds: Mapping[str, tuple[str, str]], size: float | None) -> None:
        self.ids = list(ids)
        self.rank = {uav_id: r for r, uav_id in enumerate(self.ids)}
        code = {label: n for n, label in enumerate(sorted({kinds[u][0] for u in self.ids}))}
        self.label: NDArray[np.int64] = np.array([code[kinds[u][0]] for u in self.ids], dtype=np.int64)
        self.n_labels = len(code)
        fixed_wing = [kinds[u][1] == "fixed_wing" for u in self.ids]
        self.fixed_wing: NDArray[np.bool_] = np.array(fixed_wing, dtype=np.bool_)
        self.size = size
        self._ticks: dict[int, TickRows] = {}
        self._newest = -1

    def add(self, s: UavState) -> None:
        rank = self.rank.get(s.sender)
        if rank is None or s.tick <= self._newest - KEEP_TICKS:
            return  # (not the run's; or of a tick no agent decides from any more)
        rows = self._ticks.get(s.tick)
        if rows is None:
            rows = self._ticks[s.tick] = TickRows(len(self.ids), self.size)
            if s.tick > self._newest:
                self._newest = s.tick
                for old in [t for t in self._ticks if t <= s.tick - KEEP_TICKS]:
                    del self._ticks[old]
        rows.add(rank, s)

    def at(self, tick: int) -> TickRows | None:
        return self._ticks.get(tick)

    def count(self, tick: int, me: int, cells: frozenset[tuple[int, int]] | None = None) -> int:
        """States of `tick` other than rank `me`'s, in `cells` (None: all)."""
        rows = self._ticks.get(tick)
        if rows is None:
            return 0
        own = rows.row_of.get(me)
        if cells is None:
            return rows.n - (own is not None)
        tally = rows.cells
        return sum(tally[c] for c in cells if c in tally) - (own is not None and rows.cell[own] in cells)


class HeldStates:
    """What one agent holds under a range-limited link: per UAV of the run (by rank) the sending
    tick of its freshest delivered state (`tick`, -1: none) and that state's row (`data`), and
    when it left (`left`) or was seen arriving (`forgotten`). Its own row is `me`'s."""

    def __init__(self, n: int, me: int, comm: CommParams, dt: float) -> None:
        self.me = me
        self.comm = comm
        self.dt = dt
        self.tick: NDArray[np.int64] = np.full(n, -1, dtype=np.int64)
        self.data: NDArray[np.float64] = np.zeros((n, ROW), dtype=np.float64)
        self.left: NDArray[np.int64] = np.full(n, NEVER, dtype=np.int64)
        self.forgotten: NDArray[np.bool_] = np.zeros(n, dtype=np.bool_)
        self.delivered = 0  # states the link delivered (within range at sending)
        self._gone = False  # some UAV left or is forgotten

    def leave(self, rank: int, tick: int) -> None:
        """The UAV of `rank` has no state from `tick` on (it left, or was lost)."""
        self.left[rank] = min(tick, int(self.left[rank]))
        self._gone = True

    def forget(self, rank: int) -> None:
        """We saw the swarm of the UAV of `rank` arrive: leave it out from now on."""
        self.forgotten[rank] = True
        self._gone = True

    def deliver(self, rows: TickRows | None, k: int, own: tuple[float, float, float]) -> None:
        """The tick-k states within range of `own` (our tick-k position) arrive, if tick k is a
        broadcast tick (as `CommReceiver`: sqrt(dx² + dy² + dz²) ≤ range, in that order)."""
        if rows is None or rows.n == 0 or not self.comm.broadcasts(k):
            return
        n = rows.n
        rank = rows.rank[:n]
        limit = self.comm.range
        if limit is None:
            keep = rank != self.me
        else:
            px, py, pz = rows.pos[0, :n] - own[0], rows.pos[1, :n] - own[1], rows.pos[2, :n] - own[2]
            px *= px
            py *= py
            pz *= pz
            px += py
            px += pz
            keep = np.sqrt(px, out=px) <= limit
            keep &= rank != self.me
        sel = np.flatnonzero(keep)
        to = rank[sel]
        self.tick[to] = k
        self.data[to] = rows.data[sel]
        self.delivered += len(sel)

    def view(
        self, k: int, own: tuple[float, ...]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64] | None, int]:
        """The decision of tick k+1: ranks in canonical order (ours among them, with row `own`),
        their rows (positions predicted to tick k), ages [ticks] (None: all 0) and our row. As
        `CommReceiver.view`, a state timed out is no longer held."""
        tick, me = self.tick, self.me
        tick[me] = k
        self.data[me] = own
        live = tick >= 0
        if self._gone:
            live &= self.left > k
            live &= ~self.forgotten
        idx = np.flatnonzero(live)
        age = k - tick[idx]
        if self.comm.timeout is not None:
            out = timed_out(self.comm, self.dt, age)  # (never at age 0: ours, and the fresh)
            if out.any():
                tick[idx[out]] = -1
                keep = ~out
                idx, age = idx[keep], age[keep]
        rows = self.data[idx]
        row = int(np.searchsorted(idx, me))
        stale = age > 0
        if not stale.any():
            return idx, rows, None, row
        if self.comm.prediction != "none":
            pos, vel = rows[stale, 0:3], rows[stale, 3:6]
            rows[stale, 0:3] = predicted_position(self.comm, self.dt, age[stale], pos, vel)
        return idx, rows, age, row
