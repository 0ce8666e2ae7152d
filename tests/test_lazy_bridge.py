"""The lazy subscription's wake-up accounting, driven with an in-memory stand-in for zenoh's FIFO
channel, and the eager subscription's bound (the real-router behaviour is tested in
test_distributed.py)."""

from __future__ import annotations

import asyncio
import collections
import threading
from dataclasses import dataclass

import pytest
import zenoh

from zenswarm import bus
from zenswarm.bus import _Bridge, _ChannelBridge

URGENT = "zenswarm/v1/r/clock/"


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    key_expr: str
    payload: _Payload
    kind: object = None

    def __post_init__(self) -> None:
        self.kind = zenoh.SampleKind.PUT


class _Fifo:
    def __init__(self) -> None:
        self.queue: collections.deque[_Sample] = collections.deque()

    def try_recv(self) -> _Sample | None:
        return self.queue.popleft() if self.queue else None

    def put(self, key: str, data: bytes) -> None:
        self.queue.append(_Sample(key, _Payload(data)))


async def _late(fifo: _Fifo, key: str, data: bytes, delay: float) -> None:
    await asyncio.sleep(delay)
    fifo.put(key, data)


def test_a_wake_up_that_overtook_its_sample_by_long_is_not_lost() -> None:
    # The tick's wake-up ran and its sample reached the channel only 0.3 s later (a receive thread
    # starved under load). The old accounting gave up after 50 ms and counted the sample as found,
    # so nothing woke the loop when it did arrive: the UAV slept until the run was aborted (seen
    # once at N = 30, "stalled at tick 158: no state from uav13").
    async def main() -> None:
        bridge = _ChannelBridge(asyncio.get_running_loop(), (URGENT,))
        fifo = bridge.fifo = _Fifo()
        for tick, delay in ((b"tick-1", 0.3), (b"tick-2", 0.02), (b"tick-3", 0.0)):
            fifo.put("zenswarm/v1/r/state/S0/uav2", b"state")
            bridge.signal(tick)
            late = asyncio.create_task(_late(fifo, URGENT + "tick", tick, delay))
            got: list[bytes] = []
            async with asyncio.timeout(2.0):  # the consumer's loop: wait, take what is there
                while tick not in got:
                    await bridge.ready()
                    got += [s.payload for s in bridge.drain()]
            await late
            assert got == [b"state", tick]

    asyncio.run(main())


def test_a_sample_pulled_before_its_wake_up_ran_does_not_wake_twice() -> None:
    async def main() -> None:
        bridge = _ChannelBridge(asyncio.get_running_loop(), (URGENT,))
        fifo = bridge.fifo = _Fifo()
        fifo.put(URGENT + "tick", b"tick-1")
        async with asyncio.timeout(1.0):
            await bridge.ready()  # found in the channel: due, although no wake-up ran yet
        assert [s.payload for s in bridge.drain()] == [b"tick-1"]
        bridge.signal(b"tick-1")  # its wake-up, late: nothing is owed
        assert not bridge._announced
        fifo.put("zenswarm/v1/r/state/S0/uav2", b"state")
        ready = asyncio.create_task(bridge.ready())
        await asyncio.sleep(0.05)
        assert not ready.done()  # a state alone does not wake a lazy subscription
        ready.cancel()

    asyncio.run(main())


def test_a_full_eager_subscription_holds_the_callback_back_instead_of_growing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(bus, "FIFO_CAPACITY", 4)

    async def main() -> None:
        bridge: _Bridge[int] = _Bridge(asyncio.get_running_loop())
        flood = threading.Thread(target=lambda: [bridge.push(n) for n in range(10)])
        flood.start()
        await asyncio.to_thread(flood.join, 0.3)
        assert flood.is_alive()  # the zenoh thread waits: nothing beyond the capacity is held
        assert bridge.drain() == [0, 1, 2, 3]
        got = []
        while len(got) < 6:
            got += [await bridge.get(), *bridge.drain()]
        await asyncio.to_thread(flood.join, 5.0)
        assert not flood.is_alive() and got == [4, 5, 6, 7, 8, 9]
        bridge.push(10)
        bridge.close()  # a closed subscription never holds the thread back
        blocked = threading.Thread(target=lambda: [bridge.push(n) for n in range(10)])
        blocked.start()
        await asyncio.to_thread(blocked.join, 5.0)
        assert not blocked.is_alive()

    asyncio.run(main())
