"""Wire messages of the distributed runtime (msgspec msgpack): frozen, tagged, versioned structs.

Every message carries the schema version `v` first, then the run id, the sender's id, the sim
tick and sim time [s], and a per-sender sequence number `seq` (0, 1, 2, ... on each key). All are
`array_like` (compact, fast); evolution rules: never reorder or retype fields, append new fields
at the end with defaults, bump `SCHEMA_VERSION` only for incompatible changes. The `tag` is the
wire name and never changes.

Receivers call `Inbox.accept(key, payload)`: it decodes with the one module-level decoder and
drops, and counts by reason, anything malformed, of the wrong type for its key, from another run,
of another schema version, or whose sender id does not match the key it came on (forgery). It also
binds messages to roles (control only from the clock, `Joined`/`Left` only from the UAV itself,
metrics only from the recorder) and drops states with non-finite floats. Given the run's `Roster`
(what every process knows from the scenario) it binds them to the run as well: states and UAV
messages only from roster members with their swarm, type and goal; ticks within the receiver's
window; one state per (tick, sender), the first; speeds and jumps a UAV can fly (see `Inbox`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal, NamedTuple

import msgspec
import numpy as np
from numpy.typing import NDArray

from zenswarm import keys

SCHEMA_VERSION: Final = 1
Vec3 = tuple[float, float, float]
UavType = Literal["fixed_wing", "quadrotor"]
Mode = Literal["lockstep", "realtime"]


class _Msg(msgspec.Struct, frozen=True, array_like=True, tag=True, gc=False):
    """Common head of every message (fields appear first, in this order).

    `gc=False`: messages hold only strings, numbers and containers of them, so they can never be
    part of a reference cycle; untracked, the tens of thousands a run decodes cost the cyclic GC
    nothing."""

    v: int
    run_id: str
    sender: str
    seq: int
    tick: int
    t: float  # sim time [s]


class UavState(_Msg, frozen=True, array_like=True, tag="state"):
    """A UAV's state after `tick` steps; published on `state/{cell}/{swarm}/{uav_id}` (sender = uav id)."""

    swarm: str
    uav_type: UavType
    pos: Vec3  # m
    vel: Vec3  # m/s
    goal: Vec3  # m, the swarm's end point


class Tick(_Msg, frozen=True, array_like=True, tag="tick"):
    """The clock asks every live UAV to step from tick-1 to `tick`.

    `n_states` is how many UAV states of tick-1 the clock received before sending it (lockstep:
    a UAV waits until it holds that many, so it never decides from an incomplete snapshot).
    `cells` (lockstep) splits them by the cell chunk of their keys: a UAV with spatial interest
    waits for the states of the cells it needs (`zenswarm.cells`).
    """

    mode: Mode
    n_states: int
    cells: dict[str, int] = msgspec.field(default_factory=dict)


class Start(_Msg, frozen=True, array_like=True, tag="start"):
    """The clock saw every UAV join: publish your tick-0 state. `uavs` lists the expected ids."""

    mode: Mode
    dt: float
    t_max: float
    uavs: list[str]
    period: float  # wall seconds per tick (realtime), 0 in lockstep


class Stop(_Msg, frozen=True, array_like=True, tag="stop"):
    """The run is over after `tick` (`reason`: 't_max', 'all_left', 'aborted', ...)."""

    reason: str


class Joined(_Msg, frozen=True, array_like=True, tag="joined"):
    """A UAV (sender) is up and subscribed."""

    swarm: str


class Left(_Msg, frozen=True, array_like=True, tag="left"):
    """A UAV (sender) left at `tick`; `reason` 'arrived' means its swarm arrived at tick-1.

    `stale` counts the peer states it used that were older than the previous tick (realtime).
    """

    swarm: str
    reason: str
    stale: int = 0


class Lost(_Msg, frozen=True, array_like=True, tag="lost"):
    """The clock lost `uav_id` (its liveliness token vanished) while waiting at `tick`."""

    uav_id: str
    reason: str


class Lagging(_Msg, frozen=True, array_like=True, tag="lagging"):
    """Realtime clock: these UAVs had not published tick-1 when `tick` was sent."""

    uav_ids: list[str]


class Metrics(_Msg, frozen=True, array_like=True, tag="metrics"):
    """Running metrics of the recorder after `tick` completed (None: not defined yet)."""

    n_live: int
    min_inter_swarm_m: float | None
    min_intra_swarm_m: float | None
    gaps: int
    rejected: int
    values: dict[str, float | int | None] = msgspec.field(default_factory=dict)
    stopped: str = ""  # why the recorder stopped recording, e.g. a full disk ("" while it records)


class UavStats(_Msg, frozen=True, array_like=True, tag="uav_stats"):
    """A UAV's realtime health counters after stepping to `tick`, cumulative since Start; published
    on `stats/{uav_id}` every `STATS_EVERY` ticks in realtime and once with `final` (both modes)
    when the UAV stops or leaves. A final one is the last thing the UAV publishes before `Left`: no
    state of it follows.

    `decisions`: ticks it stepped through the model; `stale_decisions`: of those, the ones made with
    at least one peer state older than the previous tick (dead-reckoned); `stale_ages`: how many
    dead-reckoned peer states had each age (ticks behind the previous tick, >= 1); `coasted`: ticks
    it flew straight on without deciding because it fell behind the clock."""

    decisions: int
    stale_decisions: int
    stale_ages: dict[int, int]
    coasted: int
    final: bool = False


STATS_EVERY: Final = 20
"""Realtime: ticks between two periodic `UavStats` of a UAV (2 s of sim time at dt = 0.1)."""

Control = Start | Stop | Joined | Left | Lost | Lagging
Message = UavState | Tick | Start | Stop | Joined | Left | Lost | Lagging | Metrics | UavStats

ENCODER: Final = msgspec.msgpack.Encoder()
DECODER: Final = msgspec.msgpack.Decoder(Message)

# which message types may arrive on which key kind
_ALLOWED: Final[dict[str, tuple[type[_Msg], ...]]] = {
    "state": (UavState,),
    "clock": (Tick,),
    "control": (Start, Stop, Joined, Left, Lost, Lagging),
    "metrics": (Metrics,),
    "stats": (UavStats,),
}


def encode(msg: Message) -> bytes:
    return ENCODER.encode(msg)


def vec3(values: Sequence[float] | NDArray[np.float64]) -> Vec3:
    """Three Python floats (bit-exact) from a numpy row or sequence."""
    return (float(values[0]), float(values[1]), float(values[2]))


@dataclass(frozen=True, slots=True)
class Member:
    """What the scenario says about one UAV of the run (every process reads the same file)."""

    swarm: str
    uav_type: str
    goal: Vec3
    start: Vec3  # its tick-0 position


PAST_TICKS: Final[Mapping[str, int]] = {"lockstep": 4, "realtime": 100}
"""How far behind the receiver's current tick a state (or `Left`) may be. Lockstep needs one (the
tick-k states are used at tick k+1); realtime tolerates UAVs that fall 10 s (at dt 0.1) behind."""
FUTURE_TICKS: Final = 4
"""How far ahead of the receiver's current tick a state may be (nobody is ahead of the clock; the
margin covers a state that overtakes the clock's tick on its way to us)."""
REALTIME_TICK_SKIP: Final = 100
"""Realtime: the largest step between two accepted ticks (lockstep: exactly one)."""
JUMP_SLACK_M: Final = 1.0
"""Added to the distance a UAV can fly between two of its states (rounding, nothing physical)."""


@dataclass(frozen=True)
class Roster:
    """The run as every process knows it before any message: the scenario's UAVs (`members`), the
    step `dt` [s], the highest speed any UAV may report, `v_bound` [m/s], and the run's last tick
    `max_tick` (None: unbounded)."""

    members: Mapping[str, Member]
    dt: float
    v_bound: float
    max_tick: int | None = None

    @classmethod
    def of(cls, scenario: object) -> Roster:
        """The roster of a `zenswarm.scenario.Scenario`: v_bound is 1.5 × the fastest of v0 and
        the initial speeds (the constraints never let a UAV exceed max(v0, its speed now))."""
        from zenswarm.scenario import Scenario

        assert isinstance(scenario, Scenario)
        p = scenario.params
        fastest = max([p.v0, *(math.sqrt(sum(c * c for c in u.velocity)) for u in scenario.uavs)])
        members = {u.id: Member(u.swarm, u.uav_type, vec3(u.target), vec3(u.position)) for u in scenario.uavs}
        return cls(members, p.dt, 1.5 * fastest, p.max_steps)


class _Route(NamedTuple):
    """What a key allows (parsed once per distinct key): its message types, the one sender allowed
    on it, and for state keys the swarm chunk. `allowed` None: the key is not this run's (or its
    role may not publish), and `reject` says why."""

    allowed: tuple[type[_Msg], ...] | None
    reject: str  # the drop reason when `allowed` is None
    sender: str
    swarm: str | None


_CONTROL_OF: Final[dict[str, tuple[type[_Msg], ...]]] = {
    "clock": (Start, Stop, Lost, Lagging),
    "uav": (Joined, Left),
}
"""Which control messages each role may publish (on `control/{role}/{id}`); other roles none."""
_DEPTH: Final = {"state": 4, "clock": 2, "control": 3, "metrics": 2, "stats": 2}
"""Chunks after the run root of each key kind (`zenswarm.keys`)."""


def _finite(*values: float) -> bool:
    return all(math.isfinite(x) for x in values)


class Inbox:
    """Validates incoming payloads for one run; counts what it drops in `rejected[reason]`.

    Without a `roster`, only what a message says about itself is checked (decoding, run, version,
    type and sender for its key, the role its key belongs to, finite floats). With the run's
    roster (every service passes it), also:

    * `unknown_sender`: a state, stats, `Joined`/`Left` or `Lost` of a UAV not in the roster (the
      scenario's ids, narrowed to the `Start`'s list once it came); `wrong_member`: a state or
      `Joined`/`Left` whose swarm (or a state whose type or goal) is not the scenario's;
    * `tick_past` / `tick_future`: a state older than the current tick minus `PAST_TICKS`, or newer
      than it plus `FUTURE_TICKS` or than the run's last tick (the current tick is the newest
      accepted `Tick`, or what the owner says with `advance`); a `Tick` that is not the next one,
      or after the run's last tick (`tick_window`); after `resume`, `resync` (see there);
    * `duplicate`: a second state of one (tick, sender), a second `Start`, a second `Left`;
    * `too_fast`: |vel| > `roster.v_bound`; `jump`: a position farther from the sender's previous
      accepted state (or its start) than v_bound · dt · ticks elapsed + `JUMP_SLACK_M`;
    * `not_started`: a `Tick` before the `Start`; `bad_start` / `bad_tick`: a `Start` listing UAVs
      outside the scenario or of another dt, a `Tick` of another mode or with more states than UAVs.

    Memory is bounded whatever arrives: per roster member a window of accepted ticks, and the
    key-verdict cache is capped in entries and key length."""

    MAX_ROUTES: Final = 10_000
    """Cached key verdicts; beyond this (a flood of distinct forged keys) keys are parsed anew."""
    MAX_CACHED_KEY: Final = 256
    """Longest key whose verdict is cached (a run's own keys are shorter: three chunks of at most
    64 characters under the root), so the cache holds at most MAX_ROUTES × this many characters."""

    def __init__(self, run_id: str, roster: Roster | None = None) -> None:
        self.run_id = run_id
        self.roster = roster
        self.rejected: Counter[str] = Counter()
        self._routes: dict[str, _Route] = {}
        self.members: set[str] = set(roster.members) if roster else set()
        self.mode: Mode | None = None  # from Start
        self.now = 0  # the receiver's current tick
        self._last_tick = 0  # of the newest accepted Tick
        self._seen: dict[str, dict[int, Vec3]] = {}  # member -> accepted tick -> position (window)
        self._anchor: dict[str, tuple[int, Vec3]] = {}  # member -> newest (tick, pos) pruned from it
        self._newest: dict[str, tuple[int, Vec3]] = {}  # member -> newest (tick, pos) accepted, or start
        self._left: set[str] = set()
        self._resync = False  # resumed: the next Tick may jump over missed ones
        if roster:
            for uav_id, m in roster.members.items():
                self._seen[uav_id] = {}
                self._anchor[uav_id] = self._newest[uav_id] = (0, m.start)

    @property
    def n_rejected(self) -> int:
        return sum(self.rejected.values())

    def by_reason(self) -> str:
        """`: reason n, ...` of what was dropped ("" if nothing), for a service's exit line."""
        if not self.rejected:
            return ""
        return ": " + ", ".join(f"{reason} {n}" for reason, n in sorted(self.rejected.items()))

    def advance(self, tick: int) -> None:
        """The receiver is now at `tick` (for a receiver that does not hear the ticks: the clock)."""
        self.now = max(self.now, tick)

    def resume(self, accepted: Sequence[Message]) -> None:
        """Continue after a restart of the receiver: `accepted` (what this run's Inbox accepted
        before, in order: a recording) is taken as accepted again. Until the next `Tick` (any tick
        after the newest, the missed ones skipped), states beyond the window are dropped as
        `resync`, not as `tick_future`."""
        for msg in accepted:
            if isinstance(msg, UavState):
                self._state_reason(msg)
            else:
                self._other_reason(msg)
        self._resync = True

    def start(self, msg: Start) -> None:
        """The run started with `msg` (the clock calls this for its own Start)."""
        self.mode = msg.mode
        if self.roster:
            self.members = set(msg.uavs) & set(self.roster.members)

    @property
    def _root_depth(self) -> int:
        return keys.run_root(self.run_id).count("/")

    def _route(self, key: str) -> _Route:
        route = self._routes.get(key)
        if route is None:
            kind = keys.kind(self.run_id, key)
            allowed = None if kind is None else _ALLOWED.get(kind)
            if kind is not None and key.count("/") != _DEPTH.get(kind, -1) + self._root_depth:
                allowed = None  # e.g. control/x/clock/clock posing as the clock's key
            reject = "wrong_run_key" if kind is None else "unknown_key"
            sender = keys.sender_of(key)
            if kind == "control" and allowed is not None:
                role = keys.last_chunks(key, 2)[0] if allowed else ""
                allowed = _CONTROL_OF.get(role)
                if role == "clock" and sender != keys.CLOCK_ID:
                    allowed = None
                reject = "wrong_role"
            elif kind == "metrics" and allowed is not None and sender != "recorder":
                allowed, reject = None, "wrong_role"
            swarm = keys.last_chunks(key, 2)[0] if kind == "state" else None
            route = _Route(allowed, reject, sender, swarm)
            if len(self._routes) < self.MAX_ROUTES and len(key) <= self.MAX_CACHED_KEY:
                self._routes[key] = route
        return route

    def accept(self, key: str, payload: bytes) -> Message | None:
        """The decoded message if it is genuine for this run, else None (and counted)."""
        route = self._route(key)
        allowed = route.allowed
        if allowed is None:
            return self._dropped(route.reject)
        try:
            msg = DECODER.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError):
            # an array_like message of a newer/older layout fails validation: check the version
            return self._dropped(self._undecodable_reason(payload))
        if msg.v != SCHEMA_VERSION:
            return self._dropped("schema_version")
        if msg.run_id != self.run_id:
            return self._dropped("wrong_run")
        if type(msg) not in allowed:
            return self._dropped("wrong_type")
        if msg.sender != route.sender:
            return self._dropped("sender_mismatch")
        if route.swarm is not None and msg.swarm != route.swarm:  # type: ignore[union-attr]
            return self._dropped("sender_mismatch")
        if not math.isfinite(msg.t):
            return self._dropped("nonfinite")
        reason = self._state_reason(msg) if isinstance(msg, UavState) else self._other_reason(msg)
        if reason is not None:
            return self._dropped(reason)
        return msg

    def _state_reason(self, s: UavState) -> str | None:
        """Why state `s` is dropped, or None (then it is remembered as accepted).

        The hot path of every receiver (a UAV of N hears N - 1 states a tick): plain arithmetic on
        the unpacked components, the jump reference read from the sender's newest accepted state
        when `s` is newer (almost always), and the window pruned in batches."""
        (px, py, pz), (vx, vy, vz), goal = s.pos, s.vel, s.goal
        # x - x is 0.0 for a finite x and NaN for an infinite or NaN one, and NaN spreads to the sum
        if (
            (px - px)
            + (py - py)
            + (pz - pz)
            + (vx - vx)
            + (vy - vy)
            + (vz - vz)
            + (goal[0] - goal[0])
            + (goal[1] - goal[1])
            + (goal[2] - goal[2])
        ) != 0.0:
            return "nonfinite"
        r = self.roster
        if r is None:
            return None
        sender, tick = s.sender, s.tick
        if sender not in self.members:
            return "unknown_sender"
        m = r.members[sender]
        if s.swarm != m.swarm or s.uav_type != m.uav_type or goal != m.goal:
            return "wrong_member"
        past = PAST_TICKS[self.mode or "realtime"]
        if tick < self.now - past or tick < 0:
            return "tick_past"
        if r.max_tick is not None and tick > r.max_tick:
            return "tick_future"
        if tick > self.now + FUTURE_TICKS:
            return "resync" if self._resync else "tick_future"
        seen = self._seen[sender]
        if tick in seen:
            return "duplicate"
        if vx * vx + vy * vy + vz * vz > r.v_bound * r.v_bound:
            return "too_fast"
        # the reference is the newest accepted state before `tick` (or the start, or the newest
        # pruned one): every pruned tick is older than every tick still in the window
        newest = self._newest[sender]
        if newest[0] < tick:
            ref_tick, (rx, ry, rz) = newest
        else:
            before = [t for t in seen if t < tick]
            ref_tick, (rx, ry, rz) = (t := max(before), seen[t]) if before else self._anchor[sender]
        reach = r.v_bound * r.dt * (tick - ref_tick) + JUMP_SLACK_M
        if (px - rx) * (px - rx) + (py - ry) * (py - ry) + (pz - rz) * (pz - rz) > reach * reach:
            return "jump"
        seen[tick] = s.pos
        if tick > newest[0]:
            self._newest[sender] = (tick, s.pos)
        if len(seen) > 2 * (past + FUTURE_TICKS + 1):  # forget what the window left behind
            old = sorted(t for t in seen if t < self.now - past)
            if old:
                self._anchor[sender] = (old[-1], seen[old[-1]])
                for t in old:
                    del seen[t]
        return None

    def _other_reason(self, msg: Message) -> str | None:
        """Why a message other than a state is dropped, or None."""
        r = self.roster
        match msg:
            case Start():
                if self.mode is not None:
                    return "duplicate"
                if r is not None and (not set(msg.uavs) <= set(r.members) or msg.dt != r.dt):
                    return "bad_start"
                self.start(msg)
            case Tick():
                if r is None:
                    return None
                if self.mode is None:
                    return "not_started"
                if msg.mode != self.mode or not 0 <= msg.n_states <= len(self.members):
                    return "bad_tick"
                step = 1 if self.mode == "lockstep" else REALTIME_TICK_SKIP
                if not self._last_tick < msg.tick <= self._last_tick + step and not (
                    self._resync and msg.tick > self._last_tick
                ):
                    return "tick_window"
                if r.max_tick is not None and msg.tick > r.max_tick:
                    return "tick_window"
                self._last_tick, self._resync = msg.tick, False
                self.advance(msg.tick)
            case Joined() | Left():
                if r is None:
                    return None
                if msg.sender not in self.members:
                    return "unknown_sender"
                if msg.swarm != r.members[msg.sender].swarm:
                    return "wrong_member"
                if isinstance(msg, Left):
                    if msg.sender in self._left:
                        return "duplicate"
                    if (
                        not self.now - PAST_TICKS[self.mode or "realtime"]
                        <= msg.tick
                        <= self.now + FUTURE_TICKS
                    ):
                        return "tick_window"
                    self._left.add(msg.sender)
            case Lost():
                if r is not None and msg.uav_id not in self.members:
                    return "unknown_sender"
            case UavStats():
                if r is not None and msg.sender not in self.members:
                    return "unknown_sender"
            case Metrics():
                vals = [x for x in (msg.min_inter_swarm_m, msg.min_intra_swarm_m) if x is not None]
                if not _finite(*vals):
                    return "nonfinite"
            case _:
                pass
        return None

    def _dropped(self, reason: str) -> Message | None:
        """Count a rejected message; always None (what `accept` returns for it)."""
        self.rejected[reason] += 1
        return None

    @staticmethod
    def _undecodable_reason(payload: bytes) -> str:
        try:
            raw = msgspec.msgpack.decode(payload)
        except msgspec.DecodeError:
            return "malformed"
        if isinstance(raw, list) and len(raw) > 1 and isinstance(raw[1], int) and raw[1] != SCHEMA_VERSION:
            return "schema_version"
        return "malformed"


WIRE_FORMAT: Final = "application/msgpack"
"""The payload format of every message (zenoh's predefined encoding of that name)."""
SCHEMA_PREFIX: Final = "zenswarm"


def schema(tag: str) -> str:
    """The schema name a sample of message `tag` carries: `zenswarm/{tag}/{SCHEMA_VERSION}`."""
    return f"{SCHEMA_PREFIX}/{tag}/{SCHEMA_VERSION}"


def wire_encoding(payload: bytes) -> str:
    """The zenoh encoding of an encoded message, `application/msgpack;zenswarm/{tag}/{v}`, read
    from the payload's head (a msgpack array whose first item is the tag); a payload that is not
    one of ours gets the bare format. Costs a few byte comparisons, no decoding."""
    n = len(payload)
    if n < 2:
        return WIRE_FORMAT
    head = payload[0]
    at = 1 if 0x90 <= head <= 0x9F else 3 if head == 0xDC else 5 if head == 0xDD else 0
    if at == 0 or at >= n or not 0xA0 <= payload[at] <= 0xBF:
        return WIRE_FORMAT
    size = payload[at] & 0x1F
    tag = payload[at + 1 : at + 1 + size]
    if len(tag) != size or tag.decode("ascii", "replace") not in TAGS:
        return WIRE_FORMAT
    return f"{WIRE_FORMAT};{schema(tag.decode('ascii'))}"


TAGS: Final = frozenset(
    str(t.__struct_config__.tag) for t in (*Control.__args__, UavState, Tick, Metrics, UavStats)
)
"""The wire names of every message type."""


def to_json_dict(msg: Message) -> dict[str, object]:
    """A message as a JSON-ready mapping: its `type` (the tag) then its fields by name."""
    return {"type": msg.__struct_config__.tag, **msgspec.structs.asdict(msg)}
