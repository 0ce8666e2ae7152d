"""The UAV agents of one process on one session and one receive path (`launch --session per-process`).

With a session per agent, every state a process hears is pulled from zenoh, decoded and checked
once per agent that subscribed to it (about 50 times in a packed airspace process), and each put
is copied by zenoh to every sibling's subscription. `SharedSession` does that work once per
process: it holds the process's subscriptions (the run's control and ticks, and under spatial
interest the union of the agents' cells, counted), takes each sample through one `Inbox`, and
hands the accepted message to every agent whose interest covers it (`Feed`). An agent still
decides from nothing but what its own subscriptions delivered (its cells; never its own state),
keeps its own neighbour table, and waits on its own feed exactly as on a bus subscription.

Under a range-limited link (`launch`'s default for a generated airspace) the process also files
each state once in a table (`zenswarm.agents.table`); once a lockstep run starts, the agents decide
from it and the feeds carry only the ticks and control messages (a state wakes the agents that wait).
"""

from __future__ import annotations

import asyncio
import collections

from zenswarm import keys
from zenswarm.agents.table import TickStates
from zenswarm.bus import Bus, BusError, Sample
from zenswarm.messages import Inbox, Left, Lost, Message, Roster, Start, Stop, Tick, UavState

ACTED_ON = (Tick, Start, Stop, Left, Lost)
"""The messages other than states that an agent acts on (`UavProcess._act`); they wake it."""
IDLE_S = 0.05
"""While no agent waits for late states, how long the pump waits for a tick or control message
before it looks again whether one does [s]."""


class Feed:
    """What one agent receives: a `Subscription`'s interface (`batch`, `eager`, `add_key`,
    `remove_key`, `close`) over the accepted messages `SharedSession` hands it."""

    def __init__(self, host: SharedSession, uav_id: str) -> None:
        self.uav_id = uav_id
        self._host = host
        self._items: collections.deque[Message] = collections.deque()
        self._event = asyncio.Event()
        self._urgent = False  # a tick or control message is queued
        self._eager = False
        self._poked = False  # states arrived in the shared table (`SharedSession.table`)
        self.closed = False
        self.keys: set[str] = set()  # cell subscriptions (`add_key`)

    def put(self, msg: Message, urgent: bool) -> None:
        self._items.append(msg)
        if urgent or self._eager:
            self._urgent |= urgent
            self._event.set()

    def close(self) -> None:
        """Stop receiving (the agent ended, or the session was lost)."""
        if not self.closed:
            self.closed = True
            self._host.drop(self)
            self._event.set()

    @property
    def eager(self) -> bool:
        """Whether every arriving message wakes `batch` (a tick waits for late states)."""
        return self._eager

    @eager.setter
    def eager(self, value: bool) -> None:
        if value != self._eager:
            self._eager = value
            self._host.eager_changed(value)
            if value and self._items:
                self._event.set()

    async def batch(self, timeout: float | None) -> list[Message]:
        """Everything queued once a tick or control message is (or, while `eager`, anything);
        raises TimeoutError after `timeout` s and BusError once closed."""
        async with asyncio.timeout(timeout):
            while not (self._urgent or (self._eager and (self._items or self._poked))):
                if self.closed:
                    raise BusError("the shared session of this process is closed")
                self._event.clear()
                await self._event.wait()
        self._urgent = self._poked = False
        out = list(self._items)
        self._items.clear()
        return out

    def add_key(self, key_expr: str) -> None:
        """Also receive the states under `key_expr` (a cell, `keys.cell_states`)."""
        if key_expr not in self.keys:
            self.keys.add(key_expr)
            self._host.add_key(key_expr, self)

    def remove_key(self, key_expr: str) -> None:
        if key_expr in self.keys:
            self.keys.discard(key_expr)
            self._host.remove_key(key_expr, self)


class SharedSession:
    """One process's receive path for its agents; run `pump()` while they fly.

    `spatial`: the agents subscribe to cells (`Feed.add_key`); else every state reaches every
    agent. Messages go to the agents in the order they arrived, as on a subscription of their own.
    `table`: the table the agents decide lockstep ticks from (`UavLogic.share`)."""

    def __init__(
        self, bus: Bus, run_id: str, roster: Roster, *, spatial: bool, table: TickStates | None = None
    ) -> None:
        self.bus = bus
        self.inbox = Inbox(run_id, roster)
        self.table = table
        self._to_feeds = True  # states go to the feeds (until a lockstep Start, with a table)
        self._spatial = spatial
        self._root = keys.run_root(run_id)
        self._state_prefix = f"{self._root}/state/"
        self._feeds: list[Feed] = []
        self._by_cell: dict[str, list[Feed]] = {}  # cell key -> the feeds that added it
        self._cell_of_key: dict[str, str] = {}  # state key -> its cell key (cache)
        self._eager = 0  # feeds that are eager
        wake = keys.wake_prefixes(run_id)
        if spatial:
            self._sub = bus.subscribe(f"{self._root}/control/**", wake_on=wake)
            self._sub.add_key(f"{self._root}/clock/**")
        else:
            self._sub = bus.subscribe(f"{self._root}/**", wake_on=wake)

    def feed(self, uav_id: str) -> Feed:
        f = Feed(self, uav_id)
        self._feeds.append(f)
        return f

    def drop(self, feed: Feed) -> None:
        for key in list(feed.keys):
            feed.remove_key(key)
        if feed.eager:
            feed.eager = False
        if feed in self._feeds:
            self._feeds.remove(feed)

    def add_key(self, key_expr: str, feed: Feed) -> None:
        feeds = self._by_cell.setdefault(key_expr, [])
        if not feeds:
            self._sub.add_key(key_expr)
        feeds.append(feed)

    def remove_key(self, key_expr: str, feed: Feed) -> None:
        feeds = self._by_cell.get(key_expr, [])
        if feed in feeds:
            feeds.remove(feed)
        if not feeds and key_expr in self._by_cell:
            del self._by_cell[key_expr]
            self._sub.remove_key(key_expr)

    def eager_changed(self, value: bool) -> None:
        self._eager += 1 if value else -1
        self._sub.eager = self._eager > 0
        if value and self._eager == 1:
            self._sub.wake()

    async def pump(self) -> None:
        """Hand what arrives to the feeds until cancelled; closes them all when it ends (a lost
        session raises `BusError` in every agent waiting on its feed)."""
        try:
            while True:
                try:
                    batch = await self._sub.batch(None if self._eager else IDLE_S)
                except TimeoutError:
                    continue
                self._dispatch(batch)
        finally:
            for f in list(self._feeds):
                f.close()

    def _dispatch(self, batch: list[Sample]) -> None:
        accept, feeds, table, tabled = self.inbox.accept, self._feeds, self.table, False
        for sample in batch:
            msg = accept(sample.key, sample.payload)
            if isinstance(msg, UavState) and table is not None:
                table.add(msg)
                tabled = True
            if isinstance(msg, UavState) and self._to_feeds:
                targets = self._by_cell.get(self._cell_key(sample.key), ()) if self._spatial else feeds
                sender = msg.sender
                for f in targets:  # (`Feed.put(msg, False)`, inlined: this runs per state and agent)
                    if f.uav_id != sender:
                        f._items.append(msg)
                        if f._eager:
                            f._event.set()
            elif isinstance(msg, ACTED_ON):  # (what an agent ignores, it is not handed)
                if isinstance(msg, Start) and table is not None:
                    self._to_feeds = msg.mode != "lockstep"
                    if self._to_feeds:
                        self.table = table = None  # (realtime: the agents decide per message)
                for f in feeds:
                    f.put(msg, True)
        if tabled and self._eager:
            for f in feeds:
                if f._eager:
                    f._poked = True
                    f._event.set()

    def _cell_key(self, state_key: str) -> str:
        """`keys.cell_states` of the cell a state key names."""
        cell = self._cell_of_key.get(state_key)
        if cell is None:
            chunk = state_key[len(self._state_prefix) :].split("/", 1)[0]
            cell = f"{self._state_prefix}{chunk}/*/*"
            if len(self._cell_of_key) < 1 << 16:
                self._cell_of_key[state_key] = cell
        return cell
