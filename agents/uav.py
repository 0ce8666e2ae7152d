"""The UAV process: an asyncio shell around `agents.logic.UavLogic`.

Lifecycle: open a client session → refuse to go on if a UAV of this id is already live in the run
(exit 2) → subscribe to the run's keys → declare the liveliness token `alive/uav/{id}` → publish
`Joined` → on the clock's `Start` publish the tick-0 state → for every `Tick(k+1)`: wait (bounded)
for the tick-k snapshot, decide, publish the tick-(k+1) state, or publish `Left` and exit when our
swarm arrived. Exits on `Stop`, SIGTERM/SIGINT, or (with `--watch-parent`) when the launcher that
started it is gone; and with a one-line error (exit 1) `CLOCK_GONE_TIMEOUT_S` after the clock's
liveliness token vanished (it died, or stopped for longer than zenoh's lease), or after the session
lost the router for as long, or after `SILENCE_TIMEOUT_S` without any message (not counted before
`Start` while the clock's token is there: it is waiting for the others to join). Realtime: every
`STATS_EVERY` ticks it publishes its health counters (`UavStats`); in both modes a final `UavStats`
precedes `Left` or the exit on `Stop` (the recorder's sign that no state follows).

One subscription covers the whole run (`zenswarm/v1/{run}/**`), so messages reach this process in
the order the router forwarded them (a peer's tick-k state before the tick that follows it). It is
lazy: peer states queue without waking the event loop; the tick wakes it, and the states are
handled in the same batch (while a tick waits for late states, every state wakes it).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from zenswarm import keys
from zenswarm.access import Auth
from zenswarm.agents.logic import UavLogic
from zenswarm.agents.shared import Feed, SharedSession
from zenswarm.agents.table import TickStates
from zenswarm.bus import Bus, BusError, Presence, Sample, Subscription
from zenswarm.cells import Interest, cell_of
from zenswarm.keys import CLOCK_ID
from zenswarm.lifecycle import ServiceError, run_service
from zenswarm.messages import (
    SCHEMA_VERSION,
    STATS_EVERY,
    Inbox,
    Joined,
    Left,
    Lost,
    Message,
    Roster,
    Start,
    Stop,
    Tick,
    UavState,
    UavStats,
    encode,
)
from zenswarm.model import canonical_order
from zenswarm.scenario import Scenario, Uav

SILENCE_TIMEOUT_S = 60.0
"""No message at all for this long means the clock (or the router) is gone."""
CLOCK_GONE_TIMEOUT_S = 5.0
"""How long after the clock's liveliness token vanished (or the router link broke) a UAV gives up;
the wait lets a `Stop` that raced the token's removal arrive."""
IDLE_CHECK_S = 1.0
"""While idle, how often a UAV looks at the clock's token and the router link [s]."""
SNAPSHOT_TIMEOUT_S = 20.0
"""Lockstep: the longest wait for the peer states a tick announced."""
REALTIME_GRACE = 0.3
"""Realtime: wait at most this fraction of a tick period for the peers' previous-tick states. Short,
so that a UAV publishes on time even when a peer is late: with a long wait (e.g. 0.9) one late UAV
makes the others late for the next tick, which cascades under load into many coasted ticks."""


class AgentError(ServiceError):
    """The run cannot continue for this UAV (message says why)."""


@dataclass
class Outcome:
    reason: str
    tick: int


class UavProcess:
    def __init__(
        self,
        scenario: Scenario,
        me: Uav,
        run_id: str,
        connect: str,
        auth: Auth | None = None,
        interest: Interest | None = None,
        processes: int | None = None,
    ) -> None:
        self.me = me
        self.run_id = run_id
        self.connect = connect
        self.auth = auth
        self.interest = interest
        self.logic = UavLogic(
            me, scenario.params, run_id, scenario.comm, scenario.comm_seed, scenario.ids, interest, processes
        )
        self.inbox = Inbox(run_id, Roster.of(scenario))
        self.state_key = keys.state(run_id, me.swarm, me.id)
        self.states_heard = 0  # peer states received (spatial interest: of the subscribed cells)
        self.declare_s = 0.0  # spent (un)declaring cell subscriptions and publishers [s]
        self.control_key = keys.control(run_id, "uav", me.id)
        self.stats_key = keys.stats(run_id, me.id)
        self._control_seq = 0
        self._stats_seq = 0
        self._stats_at = 0  # the tick // STATS_EVERY of the last periodic stats
        self._ticks: collections.deque[Tick] = collections.deque()
        self._period = 0.0
        self.skipped = 0  # realtime: ticks coasted through because this process was late
        self._clock_seen = False
        self._started = False
        self._clock_gone_at: float | None = None  # loop time the clock's token vanished
        self._router_gone_at: float | None = None  # loop time the session was first seen without a router

    async def run(
        self, on_joined: Callable[[], None] | None = None, host: SharedSession | None = None
    ) -> Outcome:
        """Fly until the end; `on_joined()` is called once this UAV has joined. With `host` (this
        process's `SharedSession`, `launch --session per-process`) the agent puts its messages and
        declares its token on that session, and receives from a `Feed` of it instead of a
        subscription of its own."""
        async with Bus(self.connect, auth=self.auth) if host is None else host.bus.share() as bus:
            await bus.refuse_live_run(self.run_id, ("uav", self.me.id))
            self.logic.warm()  # (before joining: the clock starts once all have joined)
            # lazy: peer states only queue; the clock's tick (which follows them on the router's
            # link to us) or a control message wakes us, unless we are waiting for late states
            root = keys.run_root(self.run_id)
            wake = keys.wake_prefixes(self.run_id)
            sub: Subscription[Sample] | Feed
            if host is not None:  # (the run's control and ticks, and every state or `_move`'s cells)
                sub = host.feed(self.me.id)
            elif self.interest is None:
                sub = bus.subscribe(f"{root}/**", remote_only=True, wake_on=wake)
            else:  # the run's control and ticks, and the states of the cells near us (`_move`)
                sub = bus.subscribe(f"{root}/control/**", remote_only=True, wake_on=wake)
                sub.add_key(f"{root}/clock/**")
            if self.interest is not None:
                self._move(bus, sub, self.me.position)
            clock = bus.watch_liveliness(keys.alive(self.run_id, "clock", CLOCK_ID))
            bus.declare_token(keys.alive(self.run_id, "uav", self.me.id))
            self._control(bus, Joined, tick=0, t=0.0, swarm=self.me.swarm)
            if on_joined is not None:
                on_joined()
            try:
                return await self._loop(bus, sub, clock)
            finally:
                if isinstance(sub, Feed):
                    sub.close()

    def _move(self, bus: Bus, sub: Subscription[Sample] | Feed, pos: tuple[float, float, float]) -> None:
        """Spatial interest, at the position just computed and before its state is published:
        subscribe to the cells the next decision may need (`zenswarm.cells`), and publish under
        this position's cell."""
        assert self.interest is not None
        started = time.perf_counter()
        added, removed = self.interest.update(pos[0], pos[1])
        for cell in sorted(added):  # (new ones first: a needed cell is never uncovered)
            sub.add_key(keys.cell_states(self.run_id, cell))
        for cell in sorted(removed):
            sub.remove_key(keys.cell_states(self.run_id, cell))
        key = keys.state(self.run_id, self.me.swarm, self.me.id, cell_of(pos[0], pos[1], self.interest.size))
        if key != self.state_key:
            bus.unpublish(self.state_key)
            self.state_key = key
        self.declare_s += time.perf_counter() - started

    def interest_summary(self) -> str:
        """`, cell subscriptions changed n times (x ms)` under spatial interest, and `, states
        delivered from the process's table n` when the agent decided from it, else ""."""
        out = ""
        if self.interest is not None:
            ms = self.declare_s * 1e3
            out = f", cell subscriptions changed {self.interest.changes} times ({ms:.1f} ms)"
        if self.logic.held is not None and self.logic.held.delivered:
            out += f", states delivered from the process's table {self.logic.held.delivered}"
        return out

    def _control(self, bus: Bus, cls: type[Joined] | type[Left], **fields: object) -> None:
        msg = cls(v=SCHEMA_VERSION, run_id=self.run_id, sender=self.me.id, seq=self._control_seq, **fields)  # type: ignore[arg-type]
        self._control_seq += 1
        bus.publish(self.control_key, encode(msg))

    def _stats(self, bus: Bus, *, final: bool) -> None:
        lg = self.logic
        tick = lg.state.tick
        msg = UavStats(
            v=SCHEMA_VERSION,
            run_id=self.run_id,
            sender=self.me.id,
            seq=self._stats_seq,
            tick=tick,
            t=lg.state.t,
            decisions=lg.decisions,
            stale_decisions=lg.stale_decisions,
            stale_ages=dict(lg.stale_ages),
            coasted=self.skipped,
            final=final,
        )
        self._stats_seq += 1
        bus.publish(self.stats_key, encode(msg))

    def _joining(self) -> bool:
        """Before Start, while the clock's token is there: the clock is waiting for the others to
        join (bounded by its own join timeout), which is no silence (1000 UAVs join for minutes)."""
        return not self._started and self._clock_seen and self._clock_gone_at is None

    def _check_clock(self, bus: Bus, clock: Subscription[Presence], now: float) -> None:
        """Raise AgentError once the clock's token (after we saw it) or the router link has been
        gone for `CLOCK_GONE_TIMEOUT_S`."""
        for ev in clock.pending():
            self._clock_seen |= ev.alive
            self._clock_gone_at = None if ev.alive else now
        tick = self.logic.state.tick
        if not bus.connected():  # (every token vanishes with the router: blame the router)
            if self._router_gone_at is None:
                self._router_gone_at = now
            if now - self._router_gone_at >= CLOCK_GONE_TIMEOUT_S:
                raise AgentError(
                    f"lost the router at {self.connect} for {CLOCK_GONE_TIMEOUT_S:.0f} s at tick {tick};"
                    " stopping"
                )
            return
        self._router_gone_at = None
        if (
            self._clock_seen
            and self._clock_gone_at is not None
            and now - self._clock_gone_at >= CLOCK_GONE_TIMEOUT_S
        ):
            raise AgentError(
                f"the clock is gone (its liveliness token vanished {CLOCK_GONE_TIMEOUT_S:.0f} s ago,"
                f" at tick {tick}); stopping"
            )

    async def _loop(
        self, bus: Bus, sub: Subscription[Sample] | Feed, clock: Subscription[Presence]
    ) -> Outcome:
        loop = asyncio.get_running_loop()
        waiting_since: float | None = None
        heard_at = checked_at = loop.time()
        while True:
            now = loop.time()
            if now - checked_at >= IDLE_CHECK_S:  # (not per tick: a router query costs)
                self._check_clock(bus, clock, now)
                checked_at = now
            timeout = min(IDLE_CHECK_S, max(0.0, heard_at + SILENCE_TIMEOUT_S - now))
            if self._joining():
                timeout = IDLE_CHECK_S
            if self._ticks:
                limit = (
                    SNAPSHOT_TIMEOUT_S if self._ticks[0].mode == "lockstep" else REALTIME_GRACE * self._period
                )
                if waiting_since is None:
                    waiting_since = loop.time()
                timeout = max(0.0, waiting_since + limit - loop.time())
            sub.eager = bool(self._ticks)  # a tick waits for states: wake for each of them
            try:
                batch = await sub.batch(timeout)
            except TimeoutError:
                batch = []
                if not self._ticks:
                    if loop.time() - heard_at < SILENCE_TIMEOUT_S or self._joining():
                        continue
                    raise AgentError(
                        f"no message for {SILENCE_TIMEOUT_S:.0f} s: is the clock running?"
                    ) from None
                if self._ticks[0].mode == "lockstep":
                    tick = self._ticks[0]
                    raise AgentError(
                        f"tick {tick.tick}: only {self.logic.heard(tick.tick - 1) + 1} of "
                        f"{tick.n_states} states of tick {tick.tick - 1} after {SNAPSHOT_TIMEOUT_S:.0f} s"
                    ) from None
            if batch:
                heard_at = loop.time()
            peer_state, accept, heard = self.logic.peer_state, self.inbox.accept, 0
            for item in batch:
                # the states first (most of a batch): a `Feed` hands them accepted, a subscription
                # as samples; everything else (and whatever the inbox drops) goes to `_handle`
                msg = accept(item.key, item.payload) if isinstance(item, Sample) else item
                if type(msg) is UavState:
                    peer_state(msg)
                    heard += 1
                    continue
                stop = self._handle(bus, msg)
                if stop is not None:
                    self.states_heard += heard
                    self._stats(bus, final=True)
                    return stop
            self.states_heard += heard
            # step through every tick whose snapshot is complete (realtime: or whose grace expired)
            while self._ticks:
                tick = self._ticks[0]
                expired = (
                    tick.mode == "realtime"
                    and waiting_since is not None
                    and loop.time() >= waiting_since + REALTIME_GRACE * self._period
                )
                if not (self.logic.ready(tick) or expired):
                    break
                self._ticks.popleft()
                if tick.mode == "realtime" and self._ticks:
                    # we fell behind the wall clock: skip to the newest tick, coasting meanwhile
                    tick = self._ticks.pop()
                    self._ticks.clear()
                    self.skipped += self.logic.coast_to(tick.tick - 1)
                waiting_since = loop.time() if self._ticks else None
                out = self.logic.step(tick)
                if isinstance(out, Left):
                    self._stats(bus, final=True)
                    self._control(
                        bus, Left, tick=out.tick, t=out.t, swarm=out.swarm, reason=out.reason, stale=out.stale
                    )
                    return Outcome("arrived", out.tick)
                if self.interest is not None:
                    self._move(bus, sub, out.pos)
                bus.publish(self.state_key, encode(out))
                if tick.mode == "realtime" and out.tick // STATS_EVERY > self._stats_at:
                    self._stats_at = out.tick // STATS_EVERY
                    self._stats(bus, final=False)

    def _handle(self, bus: Bus, msg: Message | None) -> Outcome | None:
        """Act on an accepted message other than a state (None: the inbox dropped it)."""
        match msg:
            case Tick():
                self._ticks.append(msg)
            case Start():
                self._started = True
                self._period = msg.period
                bus.publish(self.state_key, encode(self.logic.start(msg)))
            case Left():
                self.logic.peer_gone(msg.sender, msg.tick)
            case Lost():
                self.logic.peer_gone(msg.uav_id, msg.tick)
            case Stop():
                return Outcome(f"stopped ({msg.reason})", msg.tick)
            case _:
                pass
        return None


async def run_uav(
    scenario: Scenario,
    me: Uav,
    run_id: str,
    connect: str,
    *,
    auth: Auth | None = None,
    watch_parent: bool = False,
    interest: Interest | None = None,
) -> int:
    """Fly UAV `me` of `scenario` (its parameters and link conditions) until its swarm arrives or
    the run stops; returns the process exit code."""
    # (one UAV per process: the launch's way, `launch --per-process 1`)
    proc = UavProcess(scenario, me, run_id, connect, auth, interest, len(scenario.uavs))
    started = time.monotonic()

    async def body() -> int:
        outcome = await proc.run()
        print(
            f"uav {me.id}: {outcome.reason} at tick {outcome.tick} after {time.monotonic() - started:.1f} s"
            f" (stale peer states {proc.logic.stale_total}, ticks skipped {proc.skipped},"
            f" rejected messages {proc.inbox.n_rejected}{proc.inbox.by_reason()};"
            f" peer states heard {proc.states_heard}{proc.interest_summary()})",
            file=sys.stderr,
        )
        return 0

    return await run_service(f"uav {me.id}", body, watch_parent=watch_parent)


async def run_uavs(
    scenario: Scenario,
    mes: list[Uav],
    run_id: str,
    connect: str,
    *,
    auths: list[Auth | None],
    watch_parent: bool = False,
    interests: list[Interest | None],
    shared_session: bool = False,
) -> int:
    """Fly several UAVs in this process (`launch --per-process K`): each is its own `UavProcess`
    (own session, user, token and neighbour table) on this event loop; they join one after the
    other; one that fails does not stop the others. Returns the worst exit code.

    `shared_session` (`launch --session per-process`): one session for them all, opened as the
    first one's user (the run's ACL lets it put on every key of the UAVs it hosts), and one
    receive path (`SharedSession`) that hands each agent what its cells hold; each agent still
    declares its own publishers and token."""
    started = time.monotonic()

    joining = asyncio.Semaphore(1)  # one join at a time: 1000 simultaneous handshakes time out

    async def one(proc: UavProcess, host: SharedSession | None) -> int:
        name = f"uav {proc.me.id}"
        await joining.acquire()
        held = [True]

        def joined() -> None:
            if held:
                held.clear()
                joining.release()

        try:
            outcome = await proc.run(joined, host)
        except ServiceError as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return exc.exit_code
        finally:
            joined()
        print(
            f"{name}: {outcome.reason} at tick {outcome.tick} after {time.monotonic() - started:.1f} s"
            f" (stale peer states {proc.logic.stale_total}, ticks skipped {proc.skipped},"
            f" rejected messages {proc.inbox.n_rejected}{proc.inbox.by_reason()};"
            f" peer states heard {proc.states_heard}{proc.interest_summary()})",
            file=sys.stderr,
        )
        return 0

    async def body() -> int:
        processes = -(-len(scenario.uavs) // len(mes))  # (as many per process as here)
        procs = [
            UavProcess(scenario, me, run_id, connect, auth, interest, processes)
            for me, auth, interest in zip(mes, auths, interests, strict=True)
        ]
        if not shared_session:
            return max(await asyncio.gather(*(one(p, None) for p in procs)))
        table = None  # (a range-limited link: the agents decide lockstep ticks from one table)
        if all(p.logic.receiver is not None and p.logic.receiver.exact for p in procs):
            ids = [scenario.ids[n] for n in canonical_order(scenario.ids)]
            kinds = {u.id: (u.swarm, u.uav_type) for u in scenario.uavs}
            table = TickStates(ids, kinds, None if interests[0] is None else interests[0].size)
            for p in procs:
                p.logic.share(table)
        async with Bus(connect, auth=auths[0]) as bus:
            spatial = interests[0] is not None
            host = SharedSession(bus, run_id, Roster.of(scenario), spatial=spatial, table=table)
            pump = asyncio.create_task(host.pump())
            try:
                codes = await asyncio.gather(*(one(p, host) for p in procs))
            finally:
                pump.cancel()
                with contextlib.suppress(asyncio.CancelledError, BusError):
                    await pump
            print(
                f"uavs {mes[0].id}..{mes[-1].id}: the shared session rejected {host.inbox.n_rejected}"
                f" messages{host.inbox.by_reason()}",
                file=sys.stderr,
            )
            return max(codes)

    return await run_service(f"uavs {mes[0].id}..{mes[-1].id}", body, watch_parent=watch_parent)
