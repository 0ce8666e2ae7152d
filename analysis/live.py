"""What the live view shows, from the states it has seen (pure: no bus, no viewer).

`LiveScene` keeps each UAV's latest state; `picture()` gives the UAVs' positions and swarm
colours (the figures' palette, by sorted swarm label), the closest pair of UAVs of different
swarms and its distance, sim time and the tick rate (ticks per wall second over the last
`RATE_WINDOW_S`). A UAV that left (`Left`) is dropped from the picture.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Final

from zenswarm.messages import Left, Message, Tick, UavState

SWARM_RGB: Final = (
    (0x1F, 0x77, 0xB4),
    (0xD6, 0x27, 0x28),
    (0x2C, 0xA0, 0x2C),
    (0x94, 0x67, 0xBD),
    (0xFF, 0x7F, 0x0E),
    (0x8C, 0x56, 0x4B),
    (0xE3, 0x77, 0xC2),
    (0x17, 0xBE, 0xCF),
)
"""The swarm colours of the figures (`analysis/plots.py` SWARM_COLOURS), as RGB."""
RATE_WINDOW_S: Final = 2.0


@dataclass(frozen=True)
class Closest:
    a: str
    b: str
    distance_m: float
    pos_a: tuple[float, float, float]
    pos_b: tuple[float, float, float]


@dataclass(frozen=True)
class Picture:
    tick: int
    t: float
    ids: list[str]
    swarms: list[str]
    positions: list[tuple[float, float, float]]
    colours: list[tuple[int, int, int]]
    goals: dict[str, tuple[float, float, float]]
    closest: Closest | None
    tick_rate: float | None

    def status(self) -> str:
        """One line for a person: sim time, tick rate, the closest inter-swarm pair."""
        rate = "-" if self.tick_rate is None else f"{self.tick_rate:.1f}"
        pair = (
            "-"
            if self.closest is None
            else f"{self.closest.a}–{self.closest.b} {self.closest.distance_m:.2f} m"
        )
        return (
            f"t = {self.t:.1f} s (tick {self.tick}), {rate} ticks/s, {len(self.ids)} UAVs, "
            f"closest inter-swarm {pair}"
        )


def swarm_colours(labels: list[str]) -> dict[str, tuple[int, int, int]]:
    return {lab: SWARM_RGB[n % len(SWARM_RGB)] for n, lab in enumerate(sorted(set(labels)))}


def closest_inter_swarm(states: list[UavState]) -> Closest | None:
    """The closest pair of UAVs of different swarms (ties: the first in id order), or None."""
    best: Closest | None = None
    ordered = sorted(states, key=lambda s: s.sender)
    for n, a in enumerate(ordered):
        for b in ordered[n + 1 :]:
            if a.swarm == b.swarm:
                continue
            d = math.dist(a.pos, b.pos)
            if best is None or d < best.distance_m:
                best = Closest(a.sender, b.sender, d, a.pos, b.pos)
    return best


@dataclass
class LiveScene:
    states: dict[str, UavState] = field(default_factory=dict)
    tick: int = 0
    t: float = 0.0
    _ticks: collections.deque[tuple[float, int]] = field(default_factory=collections.deque)

    def add(self, msg: Message, wall: float) -> bool:
        """Take one accepted message seen at `wall` (monotonic s); whether the picture changed."""
        if isinstance(msg, UavState):
            old = self.states.get(msg.sender)
            if old is not None and old.tick > msg.tick:
                return False
            self.states[msg.sender] = msg
            if msg.tick > self.tick:
                self.tick, self.t = msg.tick, msg.t
            return True
        if isinstance(msg, Tick):
            self._ticks.append((wall, msg.tick))
            while self._ticks and wall - self._ticks[0][0] > RATE_WINDOW_S:
                self._ticks.popleft()
            return False
        if isinstance(msg, Left):
            return self.states.pop(msg.sender, None) is not None
        return False

    def tick_rate(self) -> float | None:
        if len(self._ticks) < 2:
            return None
        (w0, k0), (w1, k1) = self._ticks[0], self._ticks[-1]
        return (k1 - k0) / (w1 - w0) if w1 > w0 else None

    def picture(self) -> Picture:
        states = [self.states[k] for k in sorted(self.states)]
        colour = swarm_colours([s.swarm for s in states])
        return Picture(
            tick=self.tick,
            t=self.t,
            ids=[s.sender for s in states],
            swarms=[s.swarm for s in states],
            positions=[s.pos for s in states],
            colours=[colour[s.swarm] for s in states],
            goals={s.swarm: s.goal for s in states},
            closest=closest_inter_swarm(states),
            tick_rate=self.tick_rate(),
        )
