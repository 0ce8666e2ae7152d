"""Pure decision logic of one UAV process: neighbour table, Fleet assembly, CPA latch set.

No I/O, no clock: the async shell (`agents.uav`) feeds it decoded messages and publishes what it
returns. Everything a decision uses comes from peers' broadcast `UavState`s plus this UAV's own
static facts (its scenario entry and the run parameters), so the result equals the in-process
engine's row for this UAV (`zenswarm.engine.Engine.step`), bit for bit, in lockstep mode:

* at tick k+1 the fleet is every live UAV's tick-k state (own included) in canonical id order;
* if k > 0 and our swarm arrived (its centroid within `goal_radius` of its end point,
  `swarm_goal_distance`), we leave (our tick-k state is our last sample; the test is skipped while
  the engine's speed bound rules an arrival out); otherwise arrived UAVs are dropped and `decide`
  runs with us as the only focal UAV;
* `latched` is the set of peer ids toward which our previous decision set the CPA latch.

Realtime mode decides from the newest state of each peer not after tick k; a stale one (the peer
is late) is dead-reckoned to tick k at its last velocity and counted in `stale_total` (and by age,
k minus its tick, in `stale_ages`); `decisions` counts the steps decided, `stale_decisions` those
that used at least one dead-reckoned state (the UAV reports them in `UavStats`).

With imperfect links (`zenswarm.comm.CommParams`) every received peer state goes through
`CommReceiver` first: its fate (range, loss, delay, noise) is drawn by `zenswarm.comm.transmit`, it
waits until its arrival tick, and the decision of tick k+1 uses each peer's freshest delivered state
(predicted to tick k, left out after `timeout`) instead of its tick-k state; the arrival test then
runs on that view every tick. The clock and the recorder still see every true state: the model
sits on the receive path of the deciding UAV only.

Under a range-limited link the agents of one process may decide lockstep ticks from the process's
table of states instead (`share`, `zenswarm.agents.table`): the same views as arrays.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from dataclasses import dataclass
from typing import cast

import msgspec
import numpy as np
from numpy.typing import NDArray

from zenswarm.agents.table import HeldStates, TickStates
from zenswarm.arrival import speed_bound, steps_before_arrival, swarm_goal_distance
from zenswarm.cells import Interest, cell_of
from zenswarm.comm import CommParams, predicted_position, timed_out, transmit
from zenswarm.compiled import agent_path, decide, warm
from zenswarm.messages import SCHEMA_VERSION, Left, Mode, Start, Tick, UavState, vec3
from zenswarm.model import Fleet, canonical_order, dense_pairs
from zenswarm.params import Params
from zenswarm.scenario import Uav

PRUNE_EVERY = 16
"""Ticks between prunes of the neighbour table (amortises its cost; answers are unaffected)."""


class NeighbourTable:
    """The recent states of every peer, by tick (older ticks are pruned), and when peers left.

    A peer that left at tick L (it announced so while stepping to L) keeps its states of ticks
    before L: its tick L-1 state is still part of the tick L-1 fleet that everybody decides from.
    """

    def __init__(self) -> None:
        self._states: dict[str, dict[int, UavState]] = {}
        self._by_tick: dict[int, dict[str, UavState]] = {}  # the same states, by tick (`at`)
        self.left_at: dict[str, int] = {}

    def add(self, state: UavState) -> None:
        sender, tick = state.sender, state.tick
        if not self.left_at or tick < self.left_at.get(sender, tick + 1):
            history = self._states.get(sender)
            if history is None:
                history = self._states[sender] = {}
            history[tick] = state
            of_tick = self._by_tick.get(tick)
            if of_tick is None:
                of_tick = self._by_tick[tick] = {}
            of_tick[sender] = state

    def leave(self, uav_id: str, tick: int) -> None:
        """`uav_id` has no state from `tick` on."""
        self.left_at[uav_id] = min(tick, self.left_at.get(uav_id, tick))

    def is_live(self, uav_id: str, tick: int) -> bool:
        """Whether `uav_id` is part of the fleet of `tick`."""
        return self.left_at.get(uav_id, tick + 1) > tick

    def prune(self, before: int) -> None:
        """Forget states older than tick `before` (keeping each peer's newest for `latest_upto`;
        `at` answers for ticks from `before` on), and gone peers."""
        for uav_id in [u for u, left in self.left_at.items() if left < before and u in self._states]:
            for tick in self._states.pop(uav_id):
                self._by_tick.get(tick, {}).pop(uav_id, None)
        for tick in [t for t in self._by_tick if t < before]:
            del self._by_tick[tick]
        for history in self._states.values():
            if len(history) > 1:
                newest = max(history)
                for tick in [t for t in history if t < before and t != newest]:
                    del history[tick]

    def at(self, tick: int) -> list[UavState]:
        """Peer states of exactly `tick` (not pruned), in arrival order."""
        states = self._by_tick.get(tick)
        return [] if states is None else list(states.values())

    def latest_upto(self, tick: int) -> list[UavState]:
        """Each live peer's newest state not after `tick` (realtime: may be older)."""
        out = []
        for uav_id, history in self._states.items():
            ticks = [t for t in history if t <= tick]
            if ticks and self.is_live(uav_id, tick):
                out.append(history[max(ticks)])
        return out

    def __len__(self) -> int:
        return len(self._states)


class CommReceiver:
    """One UAV's receive path under the communication model (`zenswarm.comm`).

    Raw peer states wait in `received` until their fate is drawn (at the next decision, when our own
    position at their sending tick is known), then in `in_flight` until their arrival tick; `held`
    keeps per peer the freshest state delivered (its `tick` the sending tick, its pos/vel noisy).
    """

    def __init__(self, comm: CommParams, seed: int, ids: list[str], me: str, dt: float) -> None:
        self.comm = comm
        self.seed = seed
        self.dt = dt
        self.index = {uav_id: n for n, uav_id in enumerate(ids)}
        self.me = self.index[me]
        self.received: list[UavState] = []
        self.in_flight: list[tuple[int, UavState]] = []  # (arrival tick, delivered state)
        self.held: dict[str, UavState] = {}
        self.forgotten: set[str] = set()
        self.own_pos: dict[int, tuple[float, float, float]] = {}  # our true position by tick
        self.exact = (
            comm.delay == comm.delay_jitter == comm.loss == comm.loss_ratio == 0
            and comm.noise == comm.velocity_noise == 0
        )
        """Only the range decides a message's fate (it arrives at once and unchanged): `transmit`'s
        draws are skipped, with the same verdicts (`link_distance`'s arithmetic, in Python floats)."""

    def receive(self, state: UavState) -> None:
        """A peer's broadcast state came in (states of ticks that are not broadcast ticks are not sent)."""
        if self.comm.broadcasts(state.tick):
            self.received.append(state)

    def own(self, state: UavState) -> None:
        """Our own state of `state.tick` (the receiver's position at sending decides range and loss)."""
        self.own_pos[state.tick] = state.pos

    def deliver_upto(self, k: int) -> None:
        """Draw the fate of every received state sent by tick k, then deliver what arrived by k."""
        received = self.received  # (kept as one list: `UavLogic` appends to it directly)
        todo = [s for s in received if s.tick <= k]
        if len(todo) == len(received):
            received.clear()
        elif todo:
            received[:] = [s for s in received if s.tick > k]
        if todo and self.exact:
            self._deliver_in_range(todo, k)
        elif todo:
            latest = self.own_pos[max(self.own_pos)]
            sent = transmit(
                self.comm,
                self.seed,
                self.dt,
                np.array([self.index[s.sender] for s in todo], dtype=np.int64),
                np.full(len(todo), self.me, dtype=np.int64),
                np.array([s.tick for s in todo], dtype=np.int64),
                np.array([s.pos for s in todo], dtype=np.float64).reshape(-1, 3),
                np.array([s.vel for s in todo], dtype=np.float64).reshape(-1, 3),
                # realtime: our state of a coasted-over or pruned tick is unknown; the newest stands in
                np.array([self.own_pos.get(s.tick, latest) for s in todo], dtype=np.float64).reshape(-1, 3),
            )
            for n in np.flatnonzero(sent.received).tolist():
                noisy = msgspec.structs.replace(todo[n], pos=vec3(sent.pos[n]), vel=vec3(sent.vel[n]))
                self.in_flight.append((int(sent.arrival_tick[n]), noisy))
        if self.in_flight:
            still = []
            for arrival, state in self.in_flight:
                if arrival > k:
                    still.append((arrival, state))
                    continue
                held = self.held.get(state.sender)
                if held is None or state.tick > held.tick:
                    self.held[state.sender] = state
            self.in_flight = still

    def _deliver_in_range(self, todo: list[UavState], k: int) -> None:
        """`deliver_upto(k)` of an `exact` link: each state within the range arrives now, as sent."""
        held, own_pos, limit, sqrt = self.held, self.own_pos, self.comm.range, math.sqrt
        latest = own_pos[max(own_pos)]
        rx, ry, rz = own_pos.get(k, latest)  # (where we were at tick k, which most states are of)
        for s in todo:
            if limit is not None:
                sx, sy, sz = s.pos
                if s.tick == k:
                    dx, dy, dz = sx - rx, sy - ry, sz - rz
                else:
                    qx, qy, qz = own_pos.get(s.tick, latest)
                    dx, dy, dz = sx - qx, sy - qy, sz - qz
                if not sqrt(dx * dx + dy * dy + dz * dz) <= limit:
                    continue
            now = held.get(s.sender)
            if now is None or s.tick > now.tick:
                held[s.sender] = s

    def forget(self, uav_id: str) -> None:
        """We saw `uav_id`'s swarm arrive: leave it out of every later view (it may fly on a
        little in its own view; its true states still count for lockstep readiness)."""
        self.forgotten.add(uav_id)

    def view(self, k: int, table: NeighbourTable) -> list[UavState]:
        """The peers' states the decision of tick k+1 uses: per peer live at tick k (`table`) and
        not forgotten, its freshest delivered state unless timed out, its position predicted to
        tick k (`tick` stays the sending tick)."""
        if table.left_at or self.forgotten:
            gone = self.forgotten
            held = [s for uav_id, s in self.held.items() if table.is_live(uav_id, k) and uav_id not in gone]
        else:
            held = list(self.held.values())
        if self.comm.timeout is None and self.comm.prediction == "none":
            return held  # (nothing times out, and a stale state is used where it was)
        stale = [n for n, s in enumerate(held) if s.tick < k]
        if not stale:  # (a state of age 0 is never timed out and is where it is)
            return held
        age = np.array([k - held[n].tick for n in stale], dtype=np.int64)
        keep = ~timed_out(self.comm, self.dt, age)
        pos = predicted_position(
            self.comm,
            self.dt,
            age,
            np.array([held[n].pos for n in stale], dtype=np.float64).reshape(-1, 3),
            np.array([held[n].vel for n in stale], dtype=np.float64).reshape(-1, 3),
        )
        out: list[UavState | None] = list(held)
        for m, n in enumerate(stale):
            if keep[m]:
                out[n] = msgspec.structs.replace(held[n], pos=vec3(pos[m]))
            else:  # timed out for good (only a fresher state can come back): no longer held
                out[n] = None
                del self.held[held[n].sender]
        return [s for s in out if s is not None]

    def prune(self, before: int) -> None:
        """Forget our own positions older than tick `before` (keeping the newest)."""
        newest = max(self.own_pos)
        for tick in [t for t in self.own_pos if t < before and t != newest]:
            del self.own_pos[tick]


@dataclass(frozen=True, slots=True)
class Snapshot:
    """A decision's inputs: states in canonical order and the row of this UAV."""

    states: list[UavState]
    row: int
    senders: tuple[str, ...]  # of `states`, in their (canonical) order
    age: tuple[int, ...] | None = None
    """Per state, how many ticks old it is at the decision (0: fresh, ours always); None: all 0."""


class UavLogic:
    """One UAV's lockstep/realtime decision state machine.

    `comm` (with the run's `seed` and every UAV id of the scenario in canonical order, `ids`)
    sets the link conditions; None or perfect links keep the direct path. `processes` (how many UAV
    processes fly the run, None: unknown) picks the step (`zenswarm.compiled.agent_path`)."""

    def __init__(
        self,
        me: Uav,
        params: Params,
        run_id: str,
        comm: CommParams | None = None,
        seed: int = 0,
        ids: list[str] | None = None,
        interest: Interest | None = None,
        processes: int | None = None,
    ) -> None:
        self.me = me
        self.interest = interest
        self.path = agent_path(params, processes, None if ids is None else len(ids))
        """The step `decide` runs (`zenswarm.compiled.agent_path` for a run of `processes` UAV processes)."""
        """Spatial interest (`zenswarm.cells`): lockstep readiness counts only the needed cells."""
        # (of tick, the cells, the same as index pairs)
        self._needed: tuple[int, frozenset[str], frozenset[tuple[int, int]]] = (-1, frozenset(), frozenset())
        self.params = params
        self.run_id = run_id
        self.peers = NeighbourTable()
        self.latched: set[str] = set()
        self.expected: set[str] = set()  # from Start: every UAV of the run
        self.mode: Mode = "lockstep"
        self.stale_total = 0
        self.stale_ages: Counter[int] = Counter()  # dead-reckoned peer states by age [ticks]
        self.decisions = 0
        self.stale_decisions = 0
        self._seq = 0
        self._rank = None if ids is None else {ids[n]: r for r, n in enumerate(canonical_order(ids))}
        """Each UAV id's place in the canonical order of the run's ids (None: sort the senders)."""
        self._pair_cache: dict[tuple[int, int], tuple[NDArray[np.int64], NDArray[np.int64]]] = {}
        self._arrival_check: tuple[int, tuple[str, ...]] = (1, ())  # (next tick to test, of fleet)
        self.receiver: CommReceiver | None = None
        if comm is not None and not comm.perfect:
            if ids is None:
                raise ValueError("imperfect links need every UAV id of the scenario (`ids`)")
            self.receiver = CommReceiver(comm, seed, ids, me.id, params.dt)
        # (bound once: `peer_state` runs for every state heard; a period of 1 broadcasts every tick)
        self._add = self.peers.add
        self._receive = (
            None
            if self.receiver is None
            else self.receiver.received.append
            if self.receiver.comm.period == 1
            else self.receiver.receive
        )
        self.table: TickStates | None = None
        self.held: HeldStates | None = None
        self.state = self._make_state(0, me.position, me.velocity)

    def share(self, table: TickStates) -> None:
        """Decide lockstep ticks from `table`, the states this agent's process accepted, instead of
        from the states handed to `peer_state` (`agents.table`; a range-limited link only)."""
        if self.receiver is None or not self.receiver.exact:
            raise ValueError("a shared table of states serves a range-limited link only")
        self.table = table
        self.held = HeldStates(len(table.ids), table.rank[self.me.id], self.receiver.comm, self.params.dt)

    def _tabled(self, tick: Tick) -> bool:
        """Whether the decision of `tick` reads the shared table."""
        return self.held is not None and tick.mode == "lockstep"

    def warm(self) -> None:
        """Load the compiled step now (from numba's cache, ≈ 0.5 s), not while the first tick waits."""
        if self.path == "compiled":
            warm(self.params)

    # -- inputs ---------------------------------------------------------------------------------
    def start(self, msg: Start) -> UavState:
        """The clock's Start: remember the membership and mode; returns our tick-0 state."""
        self.expected = set(msg.uavs) - {self.me.id}
        self.mode = msg.mode
        return self.state

    def peer_state(self, msg: UavState) -> None:
        if msg.sender != self.me.id:
            self._add(msg)  # the true states: lockstep readiness counts them
            if self._receive is not None:
                self._receive(msg)

    def peer_gone(self, uav_id: str, tick: int) -> None:
        """`uav_id` left or was lost at `tick`: it has no state from `tick` on."""
        if uav_id != self.me.id:
            self.peers.leave(uav_id, tick)
            if self.table is not None and self.held is not None and uav_id in self.table.rank:
                self.held.leave(self.table.rank[uav_id], tick)

    def heard(self, k: int) -> int:
        """Peer states of tick `k` held for the decision of tick k+1."""
        if self.table is not None and self.held is not None:
            return self.table.count(k, self.held.me)
        return len(self.peers.at(k))

    # -- readiness ------------------------------------------------------------------------------
    def ready(self, tick: Tick) -> bool:
        """Lockstep: we hold all `n_states` states of tick-1. Realtime: every expected live peer
        has a state of tick-1 (the shell stops waiting after a grace period anyway)."""
        k = tick.tick - 1
        if self._tabled(tick):
            assert self.table is not None
            assert self.held is not None
            if self.interest is None:
                return self.table.count(k, self.held.me) + 1 >= tick.n_states
            need = self._needed_at(k)
            want = sum(tick.cells.get(c, 0) for c in need[1])
            return self.table.count(k, self.held.me, need[2]) + 1 >= want
        have = self.peers.at(k)
        if self.interest is not None:
            return self._ready_in_cells(tick, have)
        if tick.mode == "lockstep":
            return len(have) + 1 >= tick.n_states
        live = {u for u in self.expected if self.peers.is_live(u, k)}
        return {s.sender for s in have} >= live

    def _ready_in_cells(self, tick: Tick, have: list[UavState]) -> bool:
        """Spatial interest. Lockstep: we hold every tick-1 state of the cells within range of our
        tick-1 position (the clock counted them by cell; ours is one). Realtime: every live peer
        whose newest state lies in those cells has a state of tick-1."""
        assert self.interest is not None
        k = tick.tick - 1
        need, size = self._needed_at(k)[1], self.interest.size
        if tick.mode == "lockstep":
            want = sum(tick.cells.get(c, 0) for c in need)
            at, floor, held = self._needed[2], math.floor, 1  # (ours is one of them)
            for s in have:  # (`cell_of(x, y, size) in need`, on the cell indices)
                x, y, _ = s.pos
                held += (floor(x / size), floor(y / size)) in at
            return held >= want
        near = {s.sender for s in self.peers.latest_upto(k) if cell_of(s.pos[0], s.pos[1], size) in need}
        return {s.sender for s in have} >= near

    def _needed_at(self, k: int) -> tuple[int, frozenset[str], frozenset[tuple[int, int]]]:
        """The cells (keys, index pairs) within range of our tick-k position (`Interest.needed`)."""
        assert self.interest is not None
        if self._needed[0] != k:
            x, y = self.state.pos[0], self.state.pos[1]
            self._needed = (k, self.interest.needed(x, y), self.interest.needed_indices(x, y))
        return self._needed

    # -- the decision ---------------------------------------------------------------------------
    def snapshot(self, tick: Tick) -> Snapshot:
        k = tick.tick - 1
        ages: list[int] | None = None
        if self.receiver is not None:
            self.receiver.deliver_upto(k)
            others = self.receiver.view(k, self.peers)  # `tick` stays the sending tick
            ages = [k - s.tick for s in others]
        elif tick.mode == "lockstep":
            others = self.peers.at(k)
        else:
            latest = self.peers.latest_upto(k)
            ages = [k - s.tick for s in latest]
            others = [self._extrapolated(s, k) for s in latest]
        states = [*others, self.state]
        order = self._canonical(states)
        age = None if ages is None or not any(ages) else tuple(([*ages, 0])[n] for n in order)
        ordered = [states[n] for n in order]
        return Snapshot(ordered, order.index(len(states) - 1), tuple(s.sender for s in ordered), age)

    def _canonical(self, states: list[UavState]) -> list[int]:
        """Indices of `states` in canonical id order: by each id's place in the run's ids when all
        are known (a sort of ints), else by the ids themselves (`canonical_order`)."""
        if self._rank is not None:
            try:
                places = [self._rank[s.sender] for s in states]
            except KeyError:  # (a sender outside the run's ids)
                pass
            else:
                return sorted(range(len(states)), key=places.__getitem__)
        return canonical_order([s.sender for s in states])

    def coast_to(self, k: int) -> int:
        """Realtime, when this process fell behind the clock: fly straight on (constant velocity)
        up to tick k without deciding, like a real UAV would; returns the ticks skipped."""
        skipped = 0
        pos = np.asarray(self.state.pos)
        vel = np.asarray(self.state.vel)
        while self.state.tick + skipped < k:
            pos = pos + vel * self.params.dt
            skipped += 1
        if skipped:
            tick = self.state.tick + skipped
            self.state = msgspec.structs.replace(
                self.state, tick=tick, t=tick * self.params.dt, pos=vec3(pos)
            )
            if self.receiver is not None:
                self.receiver.own(self.state)
        return skipped

    def _extrapolated(self, s: UavState, k: int) -> UavState:
        """Realtime: a peer state older than tick k, dead-reckoned to k at constant velocity."""
        if s.tick >= k:
            return s
        self.stale_total += 1
        self.stale_ages[k - s.tick] += 1
        lag = (k - s.tick) * self.params.dt
        pos = vec3(np.asarray(s.pos) + np.asarray(s.vel) * lag)
        return msgspec.structs.replace(s, tick=k, t=k * self.params.dt, pos=pos)

    def step(self, tick: Tick) -> UavState | Left:
        """Our tick `tick.tick` state, or `Left` if our swarm arrived at tick-1."""
        p = self.params
        stale_before = self.stale_total
        if self._tabled(tick):
            fleet, senders, row, age = self._tabled_view(tick)
        else:
            snap = self.snapshot(tick)
            senders, row, age = snap.senders, snap.row, snap.age
            fleet = fleet_of(snap.states, age, p.dt)
        if self._arrival_possible(tick, senders, age):
            # fleet_of codes the swarms present as 0..S-1, which is the inverse np.unique would give
            dist = swarm_goal_distance(fleet, fleet.swarm)
            arrived = dist < p.goal_radius  # as the engine's `_remove_arrived`
            if arrived[row]:
                return self._left(tick, "arrived")
            if np.count_nonzero(arrived):
                keep = np.flatnonzero(~arrived)
                for n in np.flatnonzero(arrived).tolist():
                    self._arrived(senders[n], tick.tick)
                senders = tuple(senders[n] for n in keep.tolist())
                age = None if age is None else tuple(age[n] for n in keep.tolist())
                row = int(np.flatnonzero(keep == row)[0])
                fleet = fleet_subset(fleet, keep)
            elif age is None:  # (a bound from a held, older state would not hold for the true one)
                self._no_arrival_until(tick, senders, fleet, dist)
        focal = np.array([row], dtype=np.int64)
        pair_i, pair_j = self._pairs(len(senders), row)
        others = senders[:row] + senders[row + 1 :]  # the ids of pair_j, in order
        latched = (
            np.array([u in self.latched for u in others], dtype=np.bool_)
            if self.latched
            else np.zeros(len(others), dtype=np.bool_)
        )
        decision = decide(fleet, focal, pair_i, pair_j, latched, p, path=self.path)
        self.decisions += 1
        self.stale_decisions += self.stale_total > stale_before
        self.latched = {others[k] for k in decision.latched.nonzero()[0].tolist()}
        # (latches toward UAVs that are not in this fleet are dropped, as the engine clears them)
        vel = decision.vel  # (1, 3)
        pos = fleet.pos[focal] + vel * p.dt  # the engine's `pos[g] + decision.vel * dt`
        self.state = self._make_state(tick.tick, vec3(pos[0]), vec3(vel[0]))
        if tick.tick % PRUNE_EVERY == 0:  # pruning only frees memory: it never changes a snapshot
            self.peers.prune(tick.tick - 1)
            if self.receiver is not None:
                self.receiver.prune(tick.tick - 1)
        return self.state

    def _tabled_view(self, tick: Tick) -> tuple[Fleet, tuple[str, ...], int, tuple[int, ...] | None]:
        """`snapshot` and `fleet_of` from the shared table (`share`): fleet, senders, our row, ages."""
        assert self.table is not None
        assert self.held is not None
        k, s = tick.tick - 1, self.state
        self.held.deliver(self.table.at(k), k, s.pos)
        idx, rows, age, row = self.held.view(k, s.pos + s.vel + s.goal)
        ids = self.table.ids
        senders = tuple([ids[r] for r in idx.tolist()])
        label = self.table.label[idx]
        present = np.zeros(self.table.n_labels, dtype=np.int64)
        present[label] = 1
        swarm = (np.cumsum(present) - 1)[label]  # (`fleet_of`'s codes: ranks of the labels present)
        fleet = Fleet(
            pos=rows[:, 0:3],
            vel=rows[:, 3:6],
            swarm=swarm,
            goal=rows[:, 6:9],
            fixed_wing=self.table.fixed_wing[idx],
            age=None if age is None else cast(NDArray[np.float64], age * self.params.dt),
        )
        return fleet, senders, row, None if age is None else tuple(age.tolist())

    def _arrived(self, uav_id: str, tick: int) -> None:
        """`uav_id`'s swarm arrived in our view of tick-1: leave it out from now on."""
        if self.receiver is not None:
            self.receiver.forget(uav_id)
            if self.table is not None and self.held is not None:
                self.held.forget(self.table.rank[uav_id])
        else:
            self.peer_gone(uav_id, tick)

    def _arrival_possible(self, tick: Tick, senders: tuple[str, ...], age: tuple[int, ...] | None) -> bool:
        """Whether a swarm of the tick-1 fleet (of `senders`, of ages `age`) may have arrived; if
        not, the test is skipped (its answer is known: no)."""
        if tick.tick - 1 <= 0:
            return False
        exact = self.receiver is None or (self.receiver.exact and age is None)
        if tick.mode != "lockstep" or not exact:
            # dead-reckoned, delayed, noisy or held (older) peer states jump when a fresh one comes
            # in; a fleet of fresh states of a range-only link is the true one, as without links
            return True
        at, of = self._arrival_check
        return tick.tick - 1 >= at or senders != of

    def _no_arrival_until(
        self, tick: Tick, senders: tuple[str, ...], fleet: Fleet, dist: NDArray[np.float64]
    ) -> None:
        """No swarm of `fleet` arrived: skip the test while none can, as the engine does."""
        steps = steps_before_arrival(dist, speed_bound(fleet.vel, self.params), self.params)
        self._arrival_check = (tick.tick - 1 + steps, senders)

    def _pairs(self, n: int, row: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """`dense_pairs(n, [row])`, cached: (row, j) for every j != row, in j order."""
        pairs = self._pair_cache.get((n, row))
        if pairs is None:
            pairs = self._pair_cache[(n, row)] = dense_pairs(n, np.array([row], dtype=np.int64))
        return pairs

    def _left(self, tick: Tick, reason: str) -> Left:
        return Left(
            v=SCHEMA_VERSION,
            run_id=self.run_id,
            sender=self.me.id,
            seq=0,  # the shell numbers control messages
            tick=tick.tick,
            t=tick.t,
            swarm=self.me.swarm,
            reason=reason,
            stale=self.stale_total,
        )

    @property
    def next_seq(self) -> int:
        return self._seq

    def _make_state(
        self, tick: int, pos: tuple[float, float, float], vel: tuple[float, float, float]
    ) -> UavState:
        seq, self._seq = self._seq, self._seq + 1
        state = UavState(
            v=SCHEMA_VERSION,
            run_id=self.run_id,
            sender=self.me.id,
            seq=seq,
            tick=tick,
            t=tick * self.params.dt,
            swarm=self.me.swarm,
            uav_type=self.me.uav_type,
            pos=pos,
            vel=vel,
            goal=self.me.target,
        )
        if self.receiver is not None:
            self.receiver.own(state)
        return state


def fleet_subset(fleet: Fleet, keep: NDArray[np.int64]) -> Fleet:
    """The rows `keep` of `fleet` (ascending), swarm codes re-ranked: `fleet_of` of those states."""
    code = fleet.swarm[keep]
    return Fleet(
        pos=fleet.pos[keep],
        vel=fleet.vel[keep],
        swarm=np.searchsorted(np.unique(code), code),
        goal=fleet.goal[keep],
        fixed_wing=fleet.fixed_wing[keep],
        age=None if fleet.age is None else fleet.age[keep],
    )


def fleet_of(states: list[UavState], age: tuple[int, ...] | None = None, dt: float = 0.0) -> Fleet:
    """A `Fleet` of `states` (already in canonical order); swarm codes rank the labels present.

    `age` gives per state its age in ticks (None: all fresh); the fleet's ages are ticks × `dt` [s],
    the engine's arithmetic (`zenswarm.views`)."""
    swarm, fixed_wing = _membership(tuple((s.swarm, s.uav_type) for s in states))
    rows = np.array([s.pos + s.vel + s.goal for s in states], dtype=np.float64).reshape(-1, 9)
    ages = None if age is None else cast(NDArray[np.float64], np.array(age, dtype=np.int64) * dt)
    # column views: the model's operations are elementwise or copy first, so strides do not matter
    return Fleet(
        pos=rows[:, 0:3], vel=rows[:, 3:6], swarm=swarm, goal=rows[:, 6:9], fixed_wing=fixed_wing, age=ages
    )


@functools.lru_cache(maxsize=256)
def _membership(rows: tuple[tuple[str, str], ...]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Swarm codes (ranks of the labels present) and fixed-wing flags of (swarm, type) rows, cached:
    the membership of a fleet rarely changes. The arrays are read-only (shared between calls)."""
    code = {label: n for n, label in enumerate(sorted({swarm for swarm, _ in rows}))}
    swarm = np.array([code[label] for label, _ in rows], dtype=np.int64)
    fixed_wing = np.array([kind == "fixed_wing" for _, kind in rows], dtype=np.bool_)
    swarm.flags.writeable = fixed_wing.flags.writeable = False
    return swarm, fixed_wing
