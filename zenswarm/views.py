"""Every UAV's own view of the others under the communication model, for the engine, vectorised.

A UAV process decides from its own state and, per peer, the freshest state that reached it
(`zenswarm.comm`, `zenswarm.agents.logic.CommReceiver`). The engine reproduces every such view
at once: it draws each message's fate with the same `zenswarm.comm.transmit` (the draws depend
only on the message's keys, not on the batch), keeps per (receiver, sender) the freshest state
delivered, and stacks one block per receiver (its own exact state, then its view of the others,
rows in canonical order, as the UAV's fleet). `decide` then runs once per step on all blocks with
pairs only within a block, each block's own row focal: the pair order within a block is the one a
UAV process uses, so the sums, and hence the trajectories, are bit-equal.

Indices are scenario (canonical) indices; positions in m, velocities in m/s, ticks are steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zenswarm.comm import CommParams, predicted_position, timed_out, transmit
from zenswarm.vectors import F64, I64, Bool


@dataclass(frozen=True, slots=True)
class Blocks:
    """The views of the receivers, stacked: R rows, one block of rows per receiver.

    Rows of a block are in canonical order; `own_row[a]` is the row of receiver `receiver[a]`."""

    receiver: I64  # (A,) scenario index of each block's receiver, ascending
    uav: I64  # (R,) scenario index of the UAV on each row
    block: I64  # (R,) block of each row, nondecreasing
    own_row: I64  # (A,)
    pos: F64  # (R, 3) m: exact for own rows, received (noisy, predicted) for the others
    vel: F64  # (R, 3) m/s
    age: F64  # (R,) s: a·dt for a peer state a ticks old, 0 for own rows (`zenswarm.model.Fleet.age`)

    def pairs(self) -> tuple[I64, I64]:
        """Pairs (own row of the block, other row of the block), sorted by (i, j): a UAV's
        `dense_pairs` with itself as focal, per block."""
        is_own = np.zeros(len(self.uav), dtype=np.bool_)
        is_own[self.own_row] = True
        others = np.flatnonzero(~is_own)
        return self.own_row[self.block[others]], others

    def subset(self, keep: Bool, keep_block: Bool) -> Blocks:
        """The rows `keep` of the blocks `keep_block` (each kept block keeps its own row)."""
        rows = keep & keep_block[self.block]
        renumber = np.cumsum(keep_block) - 1
        new_row = np.cumsum(rows) - 1
        return Blocks(
            receiver=self.receiver[keep_block],
            uav=self.uav[rows],
            block=renumber[self.block[rows]],
            own_row=new_row[self.own_row[keep_block]],
            pos=self.pos[rows],
            vel=self.vel[rows],
            age=self.age[rows],
        )


class CommViews:
    """Per (receiver, sender): the freshest delivered state and the messages still in flight."""

    def __init__(self, comm: CommParams, seed: int, dt: float, n: int) -> None:
        self.comm = comm
        self.seed = seed
        self.dt = dt
        self.n = n
        self.held_tick: I64 = np.full((n, n), -1, dtype=np.int64)  # [receiver, sender], -1: none
        self.held_pos: F64 = np.zeros((n, n, 3))
        self.held_vel: F64 = np.zeros((n, n, 3))
        self.forgotten: Bool = np.zeros((n, n), dtype=np.bool_)  # receiver saw the sender's swarm arrive
        # arrival tick -> batches of (receiver, sender, sending tick, pos, vel)
        self.in_flight: dict[int, list[tuple[I64, I64, I64, F64, F64]]] = {}

    def exchange(self, k: int, pos: F64, vel: F64, flying: Bool) -> None:
        """The UAVs flying at tick k broadcast their tick-k states (`pos`, `vel`, (N, 3)) to each
        other, if k is a broadcast tick; then what arrives at tick k is delivered."""
        if self.comm.broadcasts(k):
            live = np.flatnonzero(flying)
            receiver = np.repeat(live, len(live))
            sender = np.tile(live, len(live))
            other = receiver != sender
            receiver, sender = receiver[other], sender[other]
            tick = np.full(len(sender), k, dtype=np.int64)
            sent = transmit(
                self.comm, self.seed, self.dt, sender, receiver, tick, pos[sender], vel[sender], pos[receiver]
            )
            got = sent.received
            for arrival in np.unique(sent.arrival_tick[got]).tolist():
                m = got & (sent.arrival_tick == arrival)
                batch = (receiver[m], sender[m], tick[m], sent.pos[m], sent.vel[m])
                self.in_flight.setdefault(int(arrival), []).append(batch)
        self._deliver(k)

    def _deliver(self, k: int) -> None:
        """Messages arriving at tick k replace the held state where they are fresher."""
        batches = self.in_flight.pop(k, [])
        if not batches:
            return
        receiver, sender, tick, pos, vel = (np.concatenate(parts) for parts in zip(*batches, strict=True))
        key = receiver * self.n + sender
        order = np.lexsort((tick, key))  # by link, then sending tick: the last of each link is freshest
        key = key[order]
        last = np.append(key[1:] != key[:-1], True)
        pick = order[last]
        r, s = receiver[pick], sender[pick]
        fresher = tick[pick] > self.held_tick[r, s]
        r, s, pick = r[fresher], s[fresher], pick[fresher]
        self.held_tick[r, s] = tick[pick]
        self.held_pos[r, s] = pos[pick]
        self.held_vel[r, s] = vel[pick]

    def blocks(self, k: int, pos: F64, vel: F64, flying: Bool) -> Blocks:
        """The view of tick k of every flying UAV: its exact state, and per peer flying at tick k
        and not forgotten its freshest delivered state, unless timed out, predicted to tick k."""
        receiver = np.flatnonzero(flying)
        tick = self.held_tick[receiver]
        visible = flying[None, :] & ~self.forgotten[receiver] & (tick >= 0)
        if self.comm.timeout is not None:
            visible &= ~timed_out(self.comm, self.dt, k - tick)
        visible[np.arange(len(receiver)), receiver] = True
        block, uav = np.nonzero(visible)  # row-major: by block, then canonical order
        own = uav == receiver[block]
        peer = np.flatnonzero(~own)
        at = (receiver[block[peer]], uav[peer])
        rows_pos = pos[uav]
        rows_vel = vel[uav]
        rows_vel[peer] = self.held_vel[at]
        age = k - self.held_tick[at]
        rows_pos[peer] = predicted_position(self.comm, self.dt, age, self.held_pos[at], rows_vel[peer])
        rows_age = np.zeros(len(uav))
        rows_age[peer] = age * self.dt  # as `zenswarm.agents.logic` computes it: ticks × dt
        own_row = np.flatnonzero(own)
        return Blocks(receiver, uav, block, own_row, rows_pos, rows_vel, rows_age)
