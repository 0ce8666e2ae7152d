"""Every UAV's own view of the others under the communication model, for the engine, vectorised.

A UAV process decides from its own state and, per peer, the freshest state that reached it
(`zenswarm.comm`, `zenswarm.agents.logic.CommReceiver`). The engine reproduces every such view
at once: it draws each message's fate with the same `zenswarm.comm.transmit` (the draws depend
only on the message's keys, not on the batch), keeps per (receiver, sender) the freshest state
delivered, and stacks one block per receiver (its own exact state, then its view of the others,
rows in canonical order, as the UAV's fleet). `decide` then runs once per step on all blocks with
pairs only within a block, each block's own row focal: the pair order within a block is the one a
UAV process uses, so the sums, and hence the trajectories, are bit-equal.

The views of several scenes (same link conditions, each its own seed) stack the same way: UAV
indices are global (scene offset + the scenario's canonical index), a link joins two UAVs of one
scene, and a message's keys are its scene's seed and the scenario indices, so each scene's views
are those it has alone (`zenswarm.optimize.batch` flies imperfect-link sweeps so).

Positions in m, velocities in m/s, ticks are steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zenswarm.arrival import swarm_goal_distance
from zenswarm.comm import CommParams, predicted_position, timed_out, transmit
from zenswarm.model import Fleet
from zenswarm.vectors import F64, I64, Bool


@dataclass(frozen=True, slots=True)
class Blocks:
    """The views of the receivers, stacked: R rows, one block of rows per receiver.

    Rows of a block are in canonical order; `own_row[a]` is the row of receiver `receiver[a]`."""

    receiver: I64  # (A,) global index of each block's receiver, ascending
    uav: I64  # (R,) global index of the UAV on each row
    link: I64  # (R,) the (receiver, row UAV) link of each row (`CommViews`)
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
            link=self.link[rows],
            block=renumber[self.block[rows]],
            own_row=new_row[self.own_row[keep_block]],
            pos=self.pos[rows],
            vel=self.vel[rows],
            age=self.age[rows],
        )


class CommViews:
    """Per link (receiver, sender of one scene): the freshest delivered state and the messages in flight.

    Scenes of `sizes` UAVs (global indices in scene order), each with its own seed in `seeds`."""

    def __init__(self, comm: CommParams, seeds: Sequence[int], dt: float, sizes: Sequence[int]) -> None:
        self.comm = comm
        self.dt = dt
        n = np.asarray(sizes, dtype=np.int64)
        offset = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
        scene = np.repeat(np.arange(len(n)), n * n)  # links by scene, receiver, sender
        first = np.concatenate([[0], np.cumsum(n * n)[:-1]]).astype(np.int64)
        local = np.arange(len(scene), dtype=np.int64) - first[scene]
        self.local_r, self.local_j = local // n[scene], local % n[scene]
        self.link_r, self.link_j = offset[scene] + self.local_r, offset[scene] + self.local_j
        self.own = self.link_r == self.link_j
        self.seed = np.asarray(seeds, dtype=np.int64)[scene]
        n_links = len(scene)
        self.held_tick: I64 = np.full(n_links, -1, dtype=np.int64)  # -1: none
        self.held_pos: F64 = np.zeros((n_links, 3))
        self.held_vel: F64 = np.zeros((n_links, 3))
        self.forgotten: Bool = np.zeros(n_links, dtype=np.bool_)  # the receiver saw the sender's swarm arrive
        # arrival tick -> batches of (link, sending tick, pos, vel)
        self.in_flight: dict[int, list[tuple[I64, I64, F64, F64]]] = {}

    def exchange(self, k: int, pos: F64, vel: F64, flying: Bool) -> None:
        """The UAVs flying at tick k broadcast their tick-k states (`pos`, `vel`, (N, 3)) to the
        others of their scene, if k is a broadcast tick; then what arrives at tick k is delivered."""
        if self.comm.broadcasts(k):
            link = np.flatnonzero(flying[self.link_r] & flying[self.link_j] & ~self.own)
            sender, receiver = self.link_j[link], self.link_r[link]
            tick = np.full(len(link), k, dtype=np.int64)
            sent = transmit(
                self.comm,
                self.seed[link],
                self.dt,
                self.local_j[link],
                self.local_r[link],
                tick,
                pos[sender],
                vel[sender],
                pos[receiver],
            )
            got = sent.received
            for arrival in sorted(set(sent.arrival_tick[got].tolist())):
                m = got & (sent.arrival_tick == arrival)
                batch = (link[m], tick[m], sent.pos[m], sent.vel[m])
                self.in_flight.setdefault(int(arrival), []).append(batch)
        self._deliver(k)

    def _deliver(self, k: int) -> None:
        """Messages arriving at tick k replace the held state where they are fresher."""
        batches = self.in_flight.pop(k, [])
        if not batches:
            return
        link, tick, pos, vel = (np.concatenate(parts) for parts in zip(*batches, strict=True))
        order = np.lexsort((tick, link))  # by link, then sending tick: the last of each link is freshest
        key = link[order]
        last = np.append(key[1:] != key[:-1], True)
        pick = order[last]
        fresher = tick[pick] > self.held_tick[link[pick]]
        pick = pick[fresher]
        at = link[pick]
        self.held_tick[at] = tick[pick]
        self.held_pos[at] = pos[pick]
        self.held_vel[at] = vel[pick]

    def blocks(self, k: int, pos: F64, vel: F64, flying: Bool) -> Blocks:
        """The view of tick k of every flying UAV: its exact state, and per peer flying at tick k
        and not forgotten its freshest delivered state, unless timed out, predicted to tick k."""
        tick = self.held_tick
        visible = flying[self.link_r] & flying[self.link_j] & ~self.forgotten & (tick >= 0)
        if self.comm.timeout is not None:
            visible &= ~timed_out(self.comm, self.dt, k - tick)
        visible |= self.own & flying[self.link_r]
        link = np.flatnonzero(visible)  # by receiver, then canonical order
        uav = self.link_j[link]
        receiver = np.flatnonzero(flying)
        block = (np.cumsum(flying) - 1)[self.link_r[link]]
        own = self.own[link]
        peer = np.flatnonzero(~own)
        at = link[peer]
        rows_pos = pos[uav]
        rows_vel = vel[uav]
        rows_vel[peer] = self.held_vel[at]
        age = k - tick[at]
        rows_pos[peer] = predicted_position(self.comm, self.dt, age, self.held_pos[at], rows_vel[peer])
        rows_age = np.zeros(len(uav))
        rows_age[peer] = age * self.dt  # as `zenswarm.agents.logic` computes it: ticks × dt
        own_row = np.flatnonzero(own)
        return Blocks(receiver, uav, link, block, own_row, rows_pos, rows_vel, rows_age)


def arrivals(blocks: Blocks, swarm: I64, goal: F64, goal_radius: float) -> tuple[Bool, Bool]:
    """Each UAV's arrival test on its own view (as `zenswarm.agents.logic.UavLogic.step`): per block,
    whether its receiver's swarm arrived in its view (it leaves), and per row, whether it is a peer
    whose swarm arrived in that view (it leaves the view for good). `swarm`, `goal`: per global UAV."""
    uav = blocks.uav
    fleet = Fleet(blocks.pos, blocks.vel, swarm[uav], goal[uav], np.zeros(len(uav), dtype=np.bool_))
    # one swarm group per (block, swarm): the centroid sums run in row order, as in a UAV's fleet
    key = blocks.block * (int(swarm.max()) + 1) + swarm[uav]
    used = np.zeros(int(key.max()) + 1 if len(key) else 0, dtype=np.bool_)
    used[key] = True
    group = (np.cumsum(used) - 1)[key]
    arrived = swarm_goal_distance(fleet, group) < goal_radius
    leaving = arrived[blocks.own_row]
    peer = arrived & ~leaving[blocks.block]
    peer[blocks.own_row] = False
    return leaving, peer
