"""The transport seam: the only module that imports zenoh.

`Bus` is an async context manager around one zenoh *client* session (config
`broker_config/client.json5`, endpoint given at run time). Zenoh has no asyncio API, so each
subscription bridges zenoh's callback thread into the event loop with a deque and a coalesced
wake-up (append, then test for "was empty", then `call_soon_threadsafe`): one wake per burst,
not per message. Callbacks only append; they never call zenoh, and block only while the
subscription holds `FIFO_CAPACITY` samples (back-pressure, as the lazy subscriptions' channel).

Foreign types stop here: subscribers yield `Sample(key, payload: bytes)` and liveliness
subscribers yield `Presence(key, alive)`; waiting on a subscription that has closed raises
`BusError` (so does iterating it: a subscription never just ends).

`Bus(endpoint, auth=Auth(...))` authenticates (usrpwd and/or mutual TLS, `zenswarm.access`); a
session the router refuses raises `AuthError` naming the endpoint and the user, an endpoint where
no router answers `ConnectError` naming it (both exit code 2).

`run_router(endpoint, overrides)` runs the embedded router (a session in mode "router") until
SIGTERM/SIGINT; `overrides` (top-level config sections: auth, ACL, TLS) go over `router.json5`.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Any, Generic, NamedTuple, Self, TypeVar

import zenoh

from zenswarm import broker_config, keys
from zenswarm.access import Auth, client_tls
from zenswarm.lifecycle import RunIdTaken, ServiceError, run_id_conflict
from zenswarm.messages import wire_encoding

T = TypeVar("T")
OPEN_TIMEOUT_S = 10.0
CLOSE_LINGER_S = 0.2
"""On a clean exit, how long a session that published stays open before it closes (so the last
batched puts go out)."""
FIFO_CAPACITY = 1 << 16
"""Samples a subscription holds before zenoh's RX thread waits for the consumer (back-pressure):
however fast a flood arrives, what waits in this process is bounded."""
PUSH_WAIT_S = 0.001
"""How often a callback blocked on a full subscription looks again."""
RUN_CHECK_PATIENCE_S = 2.0
RUN_CHECK_RETRY_S = 0.25
"""`Bus.refuse_live_run`: how long a conflicting member may take to vanish, how often to look."""
RUN_CHECK_UNANSWERED_S = 60.0
"""`Bus.refuse_live_run`: how long it asks again while its liveliness query goes unanswered."""


class Sample(NamedTuple):
    key: str
    payload: bytes


class Presence(NamedTuple):
    key: str
    alive: bool


class BusError(ServiceError):
    """The session could not be opened (router unreachable) or was used after close, or a
    subscription was waited on after it closed (the session was lost or closed). A service that
    meets one stops with it as its one-line error (`zenswarm.lifecycle.run_service`)."""


class ConnectError(BusError):
    """No router answered at the endpoint (nothing listens there, or it did not answer in time): bad
    input, exit code 2; the message names the endpoint."""

    exit_code = 2


class AuthError(BusError):
    """The router is there but refused the session (wrong or unknown user, password or
    certificate): bad input, exit code 2."""

    exit_code = 2


_CLOSED = "the subscription closed (session lost)"
# zenoh logs a refused handshake itself (with Rust source paths); the bus reports it in one line
_LOG_FILTER = "error,zenoh_transport::unicast::establishment=off,zenoh_link_tls=off"


_log_ready = False


def _init_log() -> None:
    global _log_ready
    if not _log_ready:
        zenoh.init_log_from_env_or(_LOG_FILTER)
        _log_ready = True


def _config(name: str, overrides: dict[str, Any] | None = None, **endpoints: str) -> zenoh.Config:
    conf = zenoh.Config.from_file(str(broker_config.path(name)))
    try:
        lease = broker_config.lease_ms()
    except ValueError as exc:
        raise BusError(str(exc)) from None
    if lease is not None:
        conf.insert_json5("transport/link/tx/lease", json.dumps(lease))
    for key, endpoint in endpoints.items():
        conf.insert_json5(f"{key}/endpoints", json.dumps([endpoint]))
    for key, value in (overrides or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def _client_overrides(auth: Auth | None) -> dict[str, Any]:
    if auth is None:
        return {}
    out: dict[str, Any] = {}
    if auth.credentials is not None:
        c = auth.credentials
        out["transport/auth/usrpwd"] = {"user": c.user, "password": c.password}
    if auth.tls is not None:
        out["transport/link/tls"] = client_tls(auth.tls)
    return out


def _accepts_connections(endpoint: str) -> bool:
    """Whether something accepts TCP connections at `endpoint` (`tcp/` or `tls/` HOST:PORT)."""
    host, _, port = endpoint.split("/", 1)[-1].split("#")[0].split("?")[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=1.0):
            return True
    except (OSError, ValueError):
        return False


_ENCODINGS: dict[str, zenoh.Encoding] = {}


def _encoding(payload: bytes) -> zenoh.Encoding:
    """The zenoh `Encoding` of a message payload (one object per distinct encoding)."""
    name = wire_encoding(payload)
    enc = _ENCODINGS.get(name)
    if enc is None:
        enc = _ENCODINGS[name] = zenoh.Encoding(name)
    return enc


class _Bridge(Generic[T]):
    """zenoh thread → event loop: deque + coalesced wake-up; ends when the entity is dropped."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._items: collections.deque[T] = collections.deque()
        self._event = asyncio.Event()
        self.eager = True
        self.closed = False

    def push(self, item: T) -> None:  # zenoh thread
        while len(self._items) >= FIFO_CAPACITY and not self.closed:  # as a full FIFO channel does
            time.sleep(PUSH_WAIT_S)
        self._items.append(item)
        if len(self._items) == 1:  # append-then-test: testing before appending can lose a wake-up
            self._wake()

    def close(self) -> None:  # zenoh thread (drop callback) or loop thread
        self.closed = True
        self._wake()

    def _wake(self) -> None:
        with contextlib.suppress(RuntimeError):  # the loop is already closed during shutdown
            self._loop.call_soon_threadsafe(self._event.set)

    def _pull(self) -> None:
        """Move what arrived elsewhere into `_items` (nothing to do here: `push` did it)."""

    def _due(self) -> bool:
        return bool(self._items)

    async def ready(self) -> None:
        """Return once there is something to act on."""
        while not self._due():
            if self.closed:
                raise BusError(_CLOSED)
            self._event.clear()
            if self._due():  # re-test after clearing: a push in between has set the event already
                break
            await self._event.wait()

    async def get(self) -> T:
        self._pull()
        while not self._items:
            if self.closed:
                raise BusError(_CLOSED)
            self._event.clear()
            self._pull()
            if self._items:
                break
            await self._wait()
            self._pull()
        return self._items.popleft()

    async def _wait(self) -> None:
        await self._event.wait()

    def drain(self) -> list[T]:
        """Everything queued now, without waiting. Pops one by one: `popleft` is atomic against
        the zenoh thread's `append`, whereas copy-then-clear would lose an item appended between."""
        self._pull()
        out: list[T] = []
        items = self._items
        while items:
            out.append(items.popleft())
        return out


def _take_one(counts: collections.Counter[bytes], key: bytes) -> bool:
    """Remove one `key` from `counts`; False if it held none."""
    n = counts.get(key, 0)
    if n > 1:
        counts[key] = n - 1
    elif n == 1:
        del counts[key]
    return n > 0


class _ChannelBridge(_Bridge[Sample]):
    """A *lazy* subscription: samples wait in a zenoh FIFO channel (filled by zenoh's RX thread, no
    Python per sample, no GIL) and the event loop wakes only for samples under the `wake_on` key
    prefixes, through small callback subscriptions that deliver nothing (they only note which
    payload they woke the loop for). A lockstep UAV thus wakes
    once per tick (the clock's tick, which follows the N peer states on the router's link) and
    takes the states in the same batch, in arrival order. While `eager`, the channel is polled
    every `POLL_S` for anything new (a tick waiting for late peer states).

    A wake-up can overtake its sample on the way into the channel. The wake-up callbacks therefore
    note each urgent payload they announce, and the loop keeps polling until every announced
    payload has come out of the channel: first yielding the CPU (`SPINS` times), then every
    `POLL_S`, then every `SLOW_POLL_S`. Only after `GIVE_UP_S` is an announcement dropped (a sample
    that reached a wake-up subscriber declared just before the channel, at subscription time).
    """

    POLL_S = 0.001
    SLOW_POLL_S = 0.01
    FAST_S = 0.05
    GIVE_UP_S = 5.0
    SPINS = 200

    def __init__(self, loop: asyncio.AbstractEventLoop, prefixes: tuple[str, ...]) -> None:
        super().__init__(loop)
        self.eager = False
        self.fifo: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None  # the FIFO channel
        self._prefixes = prefixes
        self._lock = threading.Lock()
        self._announced: collections.Counter[bytes] = collections.Counter()  # woken for, not pulled
        self._early: collections.Counter[bytes] = collections.Counter()  # pulled before announced
        self._found = 0  # urgent samples pulled from the channel
        self._delivered = 0  # ... of which the consumer was told about
        self.extra: dict[str, zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]] = {}  # `Subscription.add_key`
        self.declare: Callable[[str], zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]] | None = None

    def signal(self, payload: bytes) -> None:  # callback thread of a wake subscription
        with self._lock:
            if _take_one(self._early, payload):  # already pulled (so delivered): nothing to wait for
                return
            self._announced[payload] += 1
        self._wake()

    def _pull(self) -> None:
        for extra in list(self.extra.values()):
            with contextlib.suppress(zenoh.ZError):  # (undeclared meanwhile: what it held is not wanted)
                self._pull_from(extra)
        if self.fifo is not None:
            try:
                self._pull_from(self.fifo)
            except zenoh.ZError:  # the channel is undeclared (closed by us, or with its session)
                self.fifo = None
                self.closed = True

    def _pull_from(self, fifo: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]) -> None:
        put, prefixes, items = zenoh.SampleKind.PUT, self._prefixes, self._items
        while (s := fifo.try_recv()) is not None:
            if s.kind == put:
                key = str(s.key_expr)
                payload = s.payload.to_bytes()
                items.append(Sample(key, payload))
                if key.startswith(prefixes):
                    self._found += 1
                    with self._lock:
                        if not _take_one(self._announced, payload):
                            self._early[payload] += 1

    def _due(self) -> bool:
        self._pull()
        if self._found > self._delivered:
            self._delivered = self._found
            return True
        return self.eager and bool(self._items)

    async def ready(self) -> None:
        loop = self._loop
        while not self._due():
            if self.closed:
                raise BusError(_CLOSED)
            if self._announced:  # woken for a sample still on its way in
                # zenoh's receive thread is about to push it (no GIL needed): yield the CPU a few
                # times first; an event-loop timer would cost a whole millisecond (epoll's unit)
                start = loop.time()
                spins = 0
                while self._announced and not self.closed:
                    waited = loop.time() - start
                    if waited > self.GIVE_UP_S:
                        with self._lock:
                            self._announced.clear()
                        break
                    if spins < self.SPINS:
                        os.sched_yield()
                    else:
                        await asyncio.sleep(self.POLL_S if waited < self.FAST_S else self.SLOW_POLL_S)
                    spins += 1
                    self._pull()
                continue
            self._event.clear()
            if self._due():  # (it counts the delivery: leave now, do not test it again)
                break
            if self._announced:
                continue
            await self._wait()

    async def _wait(self) -> None:
        if not self.eager:
            await self._event.wait()
            return
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(self.POLL_S):
                await self._event.wait()


class Subscription(Generic[T]):
    """An async iterator over a subscription; `close()` (or leaving `async with`) undeclares it.

    Once closed (by `close()`, or by zenoh when the session is lost), waiting on it raises `BusError`."""

    def __init__(self, bridge: _Bridge[T], entities: list[zenoh.Subscriber[Any]]) -> None:
        self._bridge = bridge
        self._entities = entities

    def __aiter__(self) -> Self:
        return self

    async def __anext__(self) -> T:
        return await self._bridge.get()

    async def next(self, timeout: float) -> T:
        """The next item; raises TimeoutError after `timeout` s, BusError when closed."""
        async with asyncio.timeout(timeout):
            return await self._bridge.get()

    async def batch(self, timeout: float | None) -> list[T]:
        """Everything queued once there is something to act on (see `eager`); raises
        TimeoutError after `timeout` s (None: never) and BusError when closed. May be empty."""
        async with asyncio.timeout(timeout):
            await self._bridge.ready()
        return self._bridge.drain()

    @property
    def eager(self) -> bool:
        """Whether every arriving item wakes `batch` (always True unless subscribed with `wake_on`)."""
        return self._bridge.eager

    @eager.setter
    def eager(self, value: bool) -> None:
        self._bridge.eager = value or not isinstance(self._bridge, _ChannelBridge)

    def wake(self) -> None:
        """Make a waiting `batch` look again now (after `eager` was set)."""
        self._bridge._event.set()

    def pending(self) -> list[T]:
        """Items already received, without waiting (for batch processing after a wake-up)."""
        return self._bridge.drain()

    def add_key(self, key_expr: str) -> None:
        """A lazy subscription also receives `key_expr` (its own zenoh channel, drained with the
        others; the order between channels is not kept). Spatial interest: one per cell."""
        bridge = self._bridge
        if not isinstance(bridge, _ChannelBridge) or bridge.declare is None:
            raise TypeError("add_key needs a lazy subscription (subscribe with wake_on)")
        if key_expr not in bridge.extra:
            bridge.extra[key_expr] = bridge.declare(key_expr)

    def remove_key(self, key_expr: str) -> None:
        """Undo `add_key(key_expr)`; what its channel still held is dropped."""
        bridge = self._bridge
        extra = bridge.extra.pop(key_expr, None) if isinstance(bridge, _ChannelBridge) else None
        if extra is not None:
            extra.undeclare()

    @property
    def keys(self) -> tuple[str, ...]:
        """The key expressions added with `add_key`."""
        bridge = self._bridge
        return tuple(bridge.extra) if isinstance(bridge, _ChannelBridge) else ()

    def close(self) -> None:
        self._bridge.close()  # first: it releases a callback waiting on a full subscription
        for key_expr in self.keys:
            self.remove_key(key_expr)
        entities, self._entities = self._entities, []
        for entity in entities:
            entity.undeclare()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()


class Token:
    """A liveliness token; `close()` withdraws it (peers see the member leave)."""

    def __init__(self, entity: zenoh.LivelinessToken) -> None:
        self._entity: zenoh.LivelinessToken | None = entity

    def close(self) -> None:
        if self._entity is not None:
            self._entity.undeclare()
            self._entity = None


class Bus:
    """One zenoh client session. Use as `async with Bus(endpoint) as bus:`; always closed on exit."""

    def __init__(self, connect: str, *, auth: Auth | None = None, config: str = "client.json5") -> None:
        self.connect = connect
        self.auth = auth
        self._config_name = config
        self._session: zenoh.Session | None = None
        self._owner = True  # False for a `share()`: closing leaves the session open
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._closables: list[Subscription[Any] | Token] = []

    def share(self) -> Bus:
        """A `Bus` on this open session with publishers, subscriptions and tokens of its own,
        undeclared when it closes, which leaves the session open (the agents of one process
        sharing its session, `launch --session per-process`). Its subscriptions also receive the
        puts of the other shares of the session (`remote_only` excludes those too)."""
        child = Bus(self.connect, auth=self.auth, config=self._config_name)
        child._session, child._owner = self.session, False
        return child

    async def __aenter__(self) -> Self:
        if self._session is not None:  # (a share: the session is open already)
            return self
        _init_log()
        conf = _config(self._config_name, _client_overrides(self.auth), connect=self.connect)
        try:
            async with asyncio.timeout(OPEN_TIMEOUT_S):
                self._session = await asyncio.to_thread(zenoh.open, conf)
        except TimeoutError:
            raise ConnectError(
                f"no zenoh router answered at {self.connect} within {OPEN_TIMEOUT_S:.0f} s"
            ) from None
        except zenoh.ZError:
            if await asyncio.to_thread(_accepts_connections, self.connect):
                user = self.auth.user if self.auth is not None else "(none)"
                raise AuthError(
                    f"the zenoh router at {self.connect} refused the session of user {user}"
                    " (wrong or unknown user or password, or a missing or untrusted certificate)"
                ) from None
            raise ConnectError(
                f"cannot connect to the zenoh router at {self.connect}: nothing accepts connections there"
            ) from None
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None and self._publishers and self._session is not None:
            # a session closed right after a put can drop what is still batched: seen on a loaded
            # host, a UAV's `Left` and the clock's `Stop` (after a burst of ticks) never arrived
            await asyncio.sleep(CLOSE_LINGER_S)
        self.close()

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent; also safe from `finally`)."""
        session, self._session = self._session, None
        if session is None:
            return
        for item in reversed(self._closables):
            item.close()
        self._closables.clear()
        for pub in self._publishers.values():
            pub.undeclare()
        self._publishers.clear()
        if self._owner:
            session.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise BusError("the bus is not open")
        return self._session

    def connected(self) -> bool:
        """Whether the session holds a link to a router now (a client whose router died or stopped
        answering for a lease, 10 s, has none)."""
        return self._session is not None and bool(self._session.info.routers_zid())

    def publish(self, key: str, payload: bytes) -> None:
        """Put `payload` on `key` through a declared publisher (reliable: congestion BLOCK; batched),
        with the zenoh encoding that names its format and schema (`messages.wire_encoding`), so
        any zenoh subscriber can tell what it receives."""
        pub = self._publishers.get(key)
        if pub is None:
            # not `express`: an express message bypasses batching and goes out as its own frame,
            # so the router forwards a tick's N states to each subscriber as N separate writes and
            # every client wakes (rx thread, callback thread, event loop) once per message instead
            # of once per burst; in lockstep fan-out that divides the tick rate by about 3
            pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = pub
        pub.put(payload, encoding=_encoding(payload))

    def unpublish(self, key: str) -> None:
        """Undeclare the publisher of `key` (a UAV that moved to another cell)."""
        pub = self._publishers.pop(key, None)
        if pub is not None:
            pub.undeclare()

    def subscribe(
        self, key_expr: str, *, remote_only: bool = False, wake_on: tuple[str, ...] = ()
    ) -> Subscription[Sample]:
        """All samples on `key_expr` (PUTs only); `remote_only` skips this session's own puts.

        With `wake_on` (key prefixes ending in '/', inside `key_expr`) the subscription is lazy
        (see `_ChannelBridge`): only samples under those prefixes wake `batch`, unless `eager`.
        """
        loop = asyncio.get_running_loop()
        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        if wake_on:
            if not all(p.endswith("/") for p in wake_on):
                raise ValueError(f"wake_on prefixes must end in '/': {wake_on}")
            lazy = _ChannelBridge(loop, wake_on)

            put_kind = zenoh.SampleKind.PUT

            def waker(sample: zenoh.Sample) -> None:
                if sample.kind == put_kind:  # (the channel side keeps PUTs only, too)
                    lazy.signal(sample.payload.to_bytes())

            # the wake-ups first: a sample that reaches only them is waited for, then given up
            # (`GIVE_UP_S`); declared after the channel, 1 in 3 N=50 launches lost the Start
            wakers = [
                self.session.declare_subscriber(
                    f"{prefix}**",
                    zenoh.handlers.Callback(waker, drop=lazy.close if n == 0 else None),
                    allowed_origin=origin,
                )
                for n, prefix in enumerate(wake_on)
            ]
            lazy.fifo = self.session.declare_subscriber(
                key_expr, zenoh.handlers.FifoChannel(FIFO_CAPACITY), allowed_origin=origin
            )
            session = self.session
            lazy.declare = lambda k: session.declare_subscriber(
                k, zenoh.handlers.FifoChannel(FIFO_CAPACITY), allowed_origin=origin
            )
            return self._track(Subscription(lazy, [lazy.fifo, *wakers]))
        bridge: _Bridge[Sample] = _Bridge(loop)
        push = bridge.push
        put_kind = zenoh.SampleKind.PUT

        def on_sample(s: zenoh.Sample) -> None:
            if s.kind == put_kind:
                push(Sample(str(s.key_expr), s.payload.to_bytes()))

        entity = self.session.declare_subscriber(
            key_expr, zenoh.handlers.Callback(on_sample, drop=bridge.close), allowed_origin=origin
        )
        return self._track(Subscription(bridge, [entity]))

    def declare_token(self, key: str) -> Token:
        token = Token(self.session.liveliness().declare_token(key))
        self._closables.append(token)
        return token

    def watch_liveliness(self, key_expr: str, *, history: bool = True) -> Subscription[Presence]:
        """Members appearing (alive=True) and vanishing (alive=False) on `key_expr`."""
        bridge: _Bridge[Presence] = _Bridge(asyncio.get_running_loop())
        push = bridge.push
        put_kind = zenoh.SampleKind.PUT

        def on_sample(s: zenoh.Sample) -> None:
            push(Presence(str(s.key_expr), s.kind == put_kind))

        entity = self.session.liveliness().declare_subscriber(
            key_expr, zenoh.handlers.Callback(on_sample, drop=bridge.close), history=history
        )
        return self._track(Subscription(bridge, [entity]))

    async def alive(self, key_expr: str, *, timeout: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens present now on `key_expr` (a one-shot query)."""
        loop = asyncio.get_running_loop()
        done: asyncio.Future[None] = loop.create_future()
        found: list[str] = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                found.append(str(reply.ok.key_expr))

        def on_end() -> None:
            def finish() -> None:
                if not done.done():
                    done.set_result(None)

            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(finish)

        self.session.liveliness().get(
            key_expr, zenoh.handlers.Callback(on_reply, drop=on_end), timeout=timeout
        )
        async with asyncio.timeout(timeout + 1.0):
            await done
        return sorted(found)

    async def refuse_live_run(self, run_id: str, member: tuple[keys.Role, str] | None = None) -> None:
        """Raise `RunIdTaken` if run `run_id` already has a live member that `member` (a joining
        service's role and id; None: a launch, which tolerates none) conflicts with
        (`zenswarm.lifecycle.run_id_conflict`), still after `RUN_CHECK_PATIENCE_S` (the token of a
        killed predecessor vanishes once the router sees its link close: a restart is no conflict)."""
        # only the tokens that can conflict: a UAV asks for its own id, not the whole run's tokens
        # (N UAVs joining one after the other would fetch N²/2 tokens: minutes at N = 1000)
        if member is None:
            key = keys.all_alive(run_id)
        elif member[0] == "uav":
            key = keys.alive(run_id, *member)
        else:
            key = keys.all_alive(run_id, member[0])
        loop = asyncio.get_running_loop()
        deadline = loop.time() + RUN_CHECK_PATIENCE_S
        unanswered = loop.time() + RUN_CHECK_UNANSWERED_S
        while True:
            try:
                alive = await self.alive(key)
            except TimeoutError:  # the router is busy (a thousand sessions joining): ask again
                if loop.time() >= unanswered:
                    raise BusError(
                        f"the zenoh router at {self.connect} did not say within"
                        f" {RUN_CHECK_UNANSWERED_S:.0f} s which members of run {run_id} are live"
                    ) from None
                continue
            problem = run_id_conflict(run_id, self.connect, alive, member)
            if problem is None:
                return
            if asyncio.get_running_loop().time() >= deadline:
                raise RunIdTaken(problem)
            await asyncio.sleep(RUN_CHECK_RETRY_S)

    def _track(self, sub: Subscription[T]) -> Subscription[T]:
        self._closables.append(sub)
        return sub


def run_router(
    listen: str,
    overrides: dict[str, Any] | None = None,
    *,
    config: str = "router.json5",
    ready: threading.Event | None = None,
    stop: threading.Event | None = None,
    connect: Sequence[str] = (),
) -> None:
    """Run a zenoh router on `listen` until SIGTERM/SIGINT (or `stop` is set, when given);
    `overrides` are top-level config sections (`transport`, `access_control`) over `config`;
    `connect`: other routers to link with (zenoh retries until they answer).
    Raises ValueError for a config zenoh refuses, RuntimeError when it cannot listen."""
    _init_log()
    try:
        conf = _config(config, overrides, listen=listen)
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except (zenoh.ZError, ValueError) as exc:
        raise ValueError(f"invalid router config: {str(exc).split(' at /', 1)[0]}") from None
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise RuntimeError(f"cannot listen on {listen}: {str(exc).split(' at /', 1)[0]}") from None
    try:
        if ready is not None:
            ready.set()
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
