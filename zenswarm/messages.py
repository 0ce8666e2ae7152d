"""Wire messages of the distributed runtime (msgspec msgpack): frozen, tagged, versioned structs.

Every message carries the schema version `v` first, then the run id, the sender's id, the sim
tick and sim time [s], and a per-sender sequence number `seq` (0, 1, 2, ... on each key). All are
`array_like` (compact, fast); evolution rules: never reorder or retype fields, append new fields
at the end with defaults, bump `SCHEMA_VERSION` only for incompatible changes. The `tag` is the
wire name and never changes.

Receivers call `Inbox.accept(key, payload)`: it decodes with the one module-level decoder and
drops, and counts by reason, anything malformed, of the wrong type for its key, from another run,
of another schema version, or whose sender id does not match the key it came on (forgery).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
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
    """A UAV's state after `tick` steps; published on `state/{swarm}/{uav_id}` (sender = uav id)."""

    swarm: str
    uav_type: UavType
    pos: Vec3  # m
    vel: Vec3  # m/s
    goal: Vec3  # m, the swarm's end point


class Tick(_Msg, frozen=True, array_like=True, tag="tick"):
    """The clock asks every live UAV to step from tick-1 to `tick`.

    `n_states` is how many UAV states of tick-1 the clock received before sending it (lockstep:
    a UAV waits until it holds that many, so it never decides from an incomplete snapshot).
    """

    mode: Mode
    n_states: int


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


class _Route(NamedTuple):
    """What a key allows (parsed once per distinct key): its message types, the one sender allowed
    on it, and for state keys the swarm chunk. `allowed` None: the key is not this run's."""

    allowed: tuple[type[_Msg], ...] | None
    reject: str  # the drop reason when `allowed` is None
    sender: str
    swarm: str | None


class Inbox:
    """Validates incoming payloads for one run; counts what it drops in `rejected[reason]`."""

    MAX_ROUTES: Final = 100_000
    """Cached key verdicts; beyond this (a flood of distinct forged keys) keys are parsed anew."""

    def __init__(self, run_id: str) -> None:
        self.run_id = run_id
        self.rejected: Counter[str] = Counter()
        self._routes: dict[str, _Route] = {}

    @property
    def n_rejected(self) -> int:
        return sum(self.rejected.values())

    def _route(self, key: str) -> _Route:
        route = self._routes.get(key)
        if route is None:
            kind = keys.kind(self.run_id, key)
            allowed = None if kind is None else _ALLOWED.get(kind)
            reject = "wrong_run_key" if kind is None else "unknown_key"
            swarm = keys.last_chunks(key, 2)[0] if kind == "state" else None
            route = _Route(allowed, reject, keys.sender_of(key), swarm)
            if len(self._routes) < self.MAX_ROUTES:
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
        return msg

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
