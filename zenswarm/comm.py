"""The communication model on the receive path of every UAV: delay, loss, range, noise, period.

Pure: numpy and msgspec, no I/O, no clock. Both runtimes call the same functions: a UAV process
(`zenswarm.agents.logic`) on the peer states it receives, the engine (`zenswarm.views`) on every
sender-receiver pair at once. Ticks are the simulation's: the state of tick s is a UAV's state
after s steps of `dt` seconds.

**A message** is the state (position, velocity) that sender j broadcasts at tick s, seen by
receiver i. UAVs broadcast at the ticks s ≡ 0 (mod `period`) (tick 0 always). The message

* is never received if `range` is set and d > `range`, d = |p_j(s) − p_i(s)| [m] the
  sender-receiver distance at sending (true positions);
* is lost with probability p = 1 − (1 − `loss`)·(1 − p_d), p_d = min(1, `loss_ratio`·(d/`loss_distance`)²)
  (independent loss and Vásárhelyi's distance-dependent loss as independent events): lost if u < p;
* has the delay δ = max(0, `delay` + `delay_jitter`·(2u − 1)) [s], uniform in
  [delay − jitter, delay + jitter] clipped at 0, and reaches i at tick s + rint(δ/dt) (half to even);
* carries position noise `noise`·z [m] and velocity noise `velocity_noise`·z [m/s], z one standard
  Gaussian per component.

**Using what arrived.** The decision of tick k+1 (from the tick-k fleet) uses, per peer, the
freshest state (largest s) that has reached the receiver by tick k, with its noise. Its age is
a = k − s ticks; with `prediction` "constant_velocity" its position is moved to p + v·(a·dt), with
"none" it is used as is. A peer whose freshest state is older than `timeout` [s] (a·dt > timeout)
is left out. The own state is always exact.

**Randomness** is a pure function of (seed, sender index, receiver index, sending tick, stream),
never a sequential stream, because the engine and a UAV process draw in different orders and
batch shapes: a counter-based hash (splitmix64's mixing function, chained over the five keys, on
numpy uint64 with wrapping arithmetic) gives 64 random bits, whose top 53 make a uniform
u = bits·2⁻⁵³ in [0, 1). A standard Gaussian is the Irwin–Hall sum of 12 uniforms minus 6 (mean 0,
variance 1, support [−6, 6)), added one by one: only exactly rounded operations, so a draw is the
same whatever the batch shape. UAV indices are the canonical order of the scenario
(`zenswarm.model.canonical_order`), which every process knows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Annotated, ClassVar, Literal

import msgspec
import numpy as np
from numpy.typing import NDArray

from zenswarm.bounds import MAX_DISTANCE, MAX_SPEED, MAX_STEPS, Distance, NonNegativeDuration, explain
from zenswarm.vectors import F64, I64, Bool

Prediction = Literal["none", "constant_velocity"]


class CommParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Link conditions of a run (the `[comm]` table of a scenario; SI units). The defaults are
    perfect links: every state reaches every peer at once and exactly."""

    delay: NonNegativeDuration = 0.0
    """Mean delay of a message [s] (≥ 0); it arrives rint(delay/dt) ticks after it was sent."""
    delay_jitter: NonNegativeDuration = 0.0
    """Half-width [s] (≥ 0) of the per-message delay, uniform in [delay − jitter, delay + jitter],
    clipped at 0."""
    loss: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.0
    """Probability in [0, 1] that a message is lost, independently of everything else."""
    loss_ratio: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.0
    """Distance-dependent loss (Vásárhelyi): a message over d metres is lost with probability
    min(1, loss_ratio·(d/loss_distance)²); in [0, 1]."""
    loss_distance: Distance | None = None
    """The distance scale d_loss [m] (> 0) of `loss_ratio`; required when loss_ratio > 0."""
    range: Distance | None = None
    """Communication range [m] (> 0): a message over a longer distance is never received; None:
    unlimited."""
    noise: Annotated[float, msgspec.Meta(ge=0, le=MAX_DISTANCE)] = 0.0
    """Standard deviation [m] (≥ 0) of the Gaussian noise on each position component of a
    received state (GPS noise)."""
    velocity_noise: Annotated[float, msgspec.Meta(ge=0, le=MAX_SPEED)] = 0.0
    """Standard deviation [m/s] (≥ 0) of the Gaussian noise on each velocity component of a
    received state."""
    period: Annotated[int, msgspec.Meta(ge=1, le=MAX_STEPS)] = 1
    """Broadcast period [ticks] (≥ 1): a UAV broadcasts its state at the ticks k ≡ 0 (mod period)."""
    prediction: Prediction = "none"
    """How a held peer state of age a ticks is used: "none" as is, "constant_velocity" moved by v·a·dt."""
    timeout: NonNegativeDuration | None = None
    """Age [s] beyond which a peer's freshest state is ignored (the peer is forgotten until a
    fresher one arrives); None: never."""

    docs: ClassVar[Mapping[str, tuple[str, str]]] = MappingProxyType(
        {
            "delay": ("s", "mean delay of a message"),
            "delay_jitter": ("s", "half-width of the per-message delay (uniform in delay ± jitter, ≥ 0)"),
            "loss": ("-", "probability that a message is lost, independently"),
            "loss_ratio": ("-", "distance-dependent loss: min(1, loss_ratio·(d/loss_distance)²)"),
            "loss_distance": ("m", "distance scale of loss_ratio; required when loss_ratio > 0"),
            "range": ("m", "communication range: a message over a longer distance is never received"),
            "noise": ("m", "standard deviation of the noise on each position component of a received state"),
            "velocity_noise": ("m/s", "standard deviation of the noise on each velocity component"),
            "period": ("ticks", "a UAV broadcasts its state every period ticks"),
            "prediction": ("-", "a held peer state as is, or moved at its velocity to the decision's tick"),
            "timeout": ("s", "a peer whose freshest state is older than this is forgotten"),
        }
    )

    def __post_init__(self) -> None:
        for name in ("delay", "delay_jitter", "loss_distance", "range", "noise", "velocity_noise", "timeout"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"`{name}` must be a finite number, got {value!r}")
        if self.loss_ratio > 0 and self.loss_distance is None:
            raise ValueError("`loss_distance` is required when `loss_ratio` > 0")

    @property
    def perfect(self) -> bool:
        """Whether every state reaches every peer at once and exactly (the runtimes' fast path).

        `prediction` and `timeout` do not matter then: every held state has age 0."""
        return (
            self.delay == 0
            and self.delay_jitter == 0
            and self.loss == 0
            and self.loss_ratio == 0
            and self.range is None
            and self.noise == 0
            and self.velocity_noise == 0
            and self.period == 1
        )

    def broadcasts(self, tick: int) -> bool:
        """Whether a UAV broadcasts its state of `tick` (tick ≡ 0 mod period)."""
        return tick % self.period == 0


class CommError(ValueError):
    """Invalid link conditions (the message names the setting)."""


def comm_with(base: CommParams, changes: dict[str, object], source: str = "") -> CommParams:
    """`base` with the non-None `changes` (e.g. command-line flags), validated like a `[comm]` table;
    errors name `source` and the field (`--delay: Expected float >= 0.0`)."""
    table = {**msgspec.structs.asdict(base), **{k: v for k, v in changes.items() if v is not None}}
    try:
        return msgspec.convert(table, CommParams)
    except msgspec.ValidationError as exc:
        text = explain(str(exc))
        field = ""
        if " - at `$." in text:
            text, field = text.rsplit(" - at `$.", 1)
            field = field.rstrip("`")
        where = f"--{field.replace('_', '-')}: " if field else ""
        raise CommError(f"{source}{where}{text}") from None


def comm_from_json(text: str) -> CommParams:
    """`CommParams` from its JSON (how the launcher hands the conditions to every process);
    raises ValueError naming the problem."""
    try:
        return msgspec.json.decode(text, type=CommParams)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ValueError(f"link conditions {text!r}: {exc}") from None


# -- counter-based randomness --------------------------------------------------------------------

STREAM_LOSS = 0
"""Stream of the uniform that decides a loss."""
STREAM_DELAY = 1
"""Stream of the uniform of the delay jitter."""
STREAM_POSITION_NOISE = 16
"""First of the 3·12 streams of the position noise (component c, term t: 16 + 12c + t)."""
STREAM_VELOCITY_NOISE = 64
"""First of the 3·12 streams of the velocity noise (component c, term t: 64 + 12c + t)."""
IRWIN_HALL_TERMS = 12

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_U53 = 2.0**-53


U64 = NDArray[np.uint64]


def _mix(z: U64) -> U64:
    """splitmix64's step: add the golden gamma, then its output mix (uint64, wrapping); in place on
    a fresh array (the caller's `z` is not changed)."""
    z = z + _GOLDEN
    t = z >> _S30
    z ^= t
    z *= _MIX1
    np.right_shift(z, _S27, out=t)
    z ^= t
    z *= _MIX2
    np.right_shift(z, _S31, out=t)
    z ^= t
    return z


def _as_u64(x: int | I64) -> U64:
    """Keys as ≥1-d uint64 arrays (negative ints wrap modulo 2⁶⁴; arrays avoid scalar overflow
    warnings)."""
    return np.atleast_1d(np.asarray(x, dtype=np.int64)).astype(np.uint64)


def message_keys(seed: int | I64, sender: I64, receiver: I64, tick: I64) -> U64:
    """The hash of each message's keys, mix(mix(mix(mix(seed) ^ sender) ^ receiver) ^ tick)
    (the key arrays broadcast together; `seed` one per message or one for all, 0 ≤ seed < 2⁶³);
    its streams are drawn from it by `stream_uniforms`."""
    z = _mix(_as_u64(seed))
    z = _mix(z ^ _as_u64(sender))
    z = _mix(z ^ _as_u64(receiver))
    return _mix(z ^ _as_u64(tick))


def stream_uniforms(keys: U64, stream: int) -> F64:
    """Uniforms in [0, 1), one per message: the top 53 bits of mix(keys ^ stream), times 2⁻⁵³."""
    out: F64 = _uniform_streams(keys, np.array([stream], dtype=np.uint64))[0]
    return out


def _uniform_streams(keys: U64, streams: U64) -> F64:
    """(S, M) uniforms: message m's uniform of each stream s, as `stream_uniforms` draws them."""
    z = _mix(streams[:, None] ^ keys[None, :])
    z >>= _S11
    out: F64 = z.astype(np.float64)
    out *= _U53
    return out


def uniforms(seed: int | I64, sender: I64, receiver: I64, tick: I64, stream: int) -> F64:
    """Uniforms in [0, 1), one per message of keys (seed, sender, receiver, tick) and `stream`."""
    return stream_uniforms(message_keys(seed, sender, receiver, tick), stream)


def stream_gaussians(keys: U64, first_stream: int, components: int = 1) -> F64:
    """Standard Gaussians, one per message (or (M, `components`), component c from the streams
    first_stream + 12c …): Irwin–Hall, Σ of the uniforms of streams first_stream … first_stream + 11,
    added one by one in stream order, minus 6."""
    streams = np.arange(first_stream, first_stream + IRWIN_HALL_TERMS * components, dtype=np.uint64)
    u = _uniform_streams(keys, streams).reshape(components, IRWIN_HALL_TERMS, len(keys))
    total = u[:, 0].copy()
    for term in range(1, IRWIN_HALL_TERMS):
        total += u[:, term]
    total -= 6.0
    return total[0] if components == 1 else np.ascontiguousarray(total.T)


def gaussians(seed: int | I64, sender: I64, receiver: I64, tick: I64, first_stream: int) -> F64:
    """Standard Gaussians, one per message of keys (seed, sender, receiver, tick) (`stream_gaussians`)."""
    return stream_gaussians(message_keys(seed, sender, receiver, tick), first_stream)


# -- the per-message draws ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Transmission:
    """What becomes of M messages: whether each is received, when, and the state it carries."""

    received: Bool  # (M,)
    arrival_tick: I64  # (M,), where received (else the sending tick)
    pos: F64  # (M, 3) m, with the position noise
    vel: F64  # (M, 3) m/s, with the velocity noise


def link_distance(sender_pos: F64, receiver_pos: F64) -> F64:
    """Sender-receiver distances d [m] of (M, 3) positions: √(dx² + dy² + dz²), added in that order."""
    dx = sender_pos[:, 0] - receiver_pos[:, 0]
    dy = sender_pos[:, 1] - receiver_pos[:, 1]
    dz = sender_pos[:, 2] - receiver_pos[:, 2]
    out: F64 = np.sqrt(dx * dx + dy * dy + dz * dz)
    return out


def loss_probability(comm: CommParams, d: F64) -> F64:
    """p = 1 − (1 − loss)·(1 − min(1, loss_ratio·(d/loss_distance)²)) per distance d [m]."""
    if comm.loss_ratio > 0:
        assert comm.loss_distance is not None  # CommParams checks it
        x = d / comm.loss_distance
        p_d = np.minimum(1.0, comm.loss_ratio * (x * x))
    else:
        p_d = np.zeros_like(d)
    out: F64 = 1.0 - (1.0 - comm.loss) * (1.0 - p_d)
    return out


def transmit(
    comm: CommParams,
    seed: int | I64,
    dt: float,
    sender: I64,
    receiver: I64,
    tick: I64,
    sender_pos: F64,
    sender_vel: F64,
    receiver_pos: F64,
) -> Transmission:
    """The fate of M broadcast messages (sender, receiver indices (M,), sending ticks (M,), the
    sender's state and the receiver's position at sending, (M, 3)): range, loss, delay and noise
    as in the module docstring. Every draw is a function of its message's keys alone, so any
    batch of messages gives the same answer for each. The caller sends only on broadcast ticks."""
    sender = np.asarray(sender, dtype=np.int64)
    receiver = np.asarray(receiver, dtype=np.int64)
    tick = np.asarray(tick, dtype=np.int64)
    m = len(sender)
    keys = message_keys(seed, sender, receiver, tick)
    received = np.ones(m, dtype=np.bool_)
    if comm.range is not None or comm.loss > 0 or comm.loss_ratio > 0:
        d = link_distance(sender_pos, receiver_pos)
        if comm.range is not None:
            received &= d <= comm.range
        if comm.loss > 0 or comm.loss_ratio > 0:
            u = stream_uniforms(keys, STREAM_LOSS)
            received &= ~(u < loss_probability(comm, d))
    arrival = tick.copy()
    if comm.delay > 0 or comm.delay_jitter > 0:
        delay = np.full(m, comm.delay)
        if comm.delay_jitter > 0:
            u = stream_uniforms(keys, STREAM_DELAY)
            delay = np.maximum(0.0, comm.delay + comm.delay_jitter * (2.0 * u - 1.0))
        arrival = tick + np.rint(delay / dt).astype(np.int64)
    pos = _noisy(sender_pos, comm.noise, keys, STREAM_POSITION_NOISE)
    vel = _noisy(sender_vel, comm.velocity_noise, keys, STREAM_VELOCITY_NOISE)
    return Transmission(received, arrival, pos, vel)


def _noisy(x: F64, sigma: float, keys: U64, first: int) -> F64:
    """x (M, 3) plus σ·z per component (z standard Gaussian, streams first + 12c …); x if σ = 0."""
    if sigma == 0:
        return np.array(x, dtype=np.float64, copy=True).reshape(-1, 3)
    out: F64 = x + sigma * stream_gaussians(keys, first, components=3)
    return out


# -- using the held states ----------------------------------------------------------------------


def timed_out(comm: CommParams, dt: float, age: I64) -> Bool:
    """Per held state of `age` ticks: whether it is older than `timeout` (a·dt > timeout)."""
    if comm.timeout is None:
        return np.zeros(np.shape(age), dtype=np.bool_)
    out: Bool = np.asarray(age, dtype=np.int64) * dt > comm.timeout
    return out


def predicted_position(comm: CommParams, dt: float, age: I64, pos: F64, vel: F64) -> F64:
    """Positions (M, 3) [m] of held states of `age` (M,) ticks at the decision's tick: p + v·(a·dt)
    with "constant_velocity" where a > 0, else p."""
    pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
    if comm.prediction == "none":
        return pos
    age = np.asarray(age, dtype=np.int64)
    lag = (age * dt)[:, None]
    out: F64 = np.where((age > 0)[:, None], pos + np.asarray(vel, dtype=np.float64).reshape(-1, 3) * lag, pos)
    return out
