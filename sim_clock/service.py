"""The clock service: the asyncio shell around `sim_clock.clock`.

It refuses a run that already has a live clock (exit 2), waits (bounded) until every UAV of the
scenario (and, if asked, the recorder) holds a liveliness token, publishes `Start`, then drives
the ticks:

* lockstep: `Tick(k+1)` as soon as every live UAV has published tick k or left;
* realtime: `Tick(k+1)` every dt/rate wall seconds (monotonic schedule, no drift); UAVs that had
  not published tick k are reported in a `Lagging` message.

A UAV whose token vanishes while it is live is reported with `Lost` and removed. At the end it
publishes `Stop` (reason 't_max', 'all_left' or 'aborted').

In lockstep, a run that waits for the recorder also keeps within `recorder_lag_ticks` of the
last tick the recorder reported complete (its `Metrics`), while the recorder's token is there.
"""

from __future__ import annotations

import asyncio
import sys
import time
from dataclasses import dataclass, field

from zenswarm import keys
from zenswarm.access import Auth
from zenswarm.bus import Bus, Presence, Sample, Subscription
from zenswarm.keys import CLOCK_ID, RECORDER_ID
from zenswarm.lifecycle import ServiceError, join_timeout_s, run_service
from zenswarm.messages import (
    SCHEMA_VERSION,
    Inbox,
    Lagging,
    Left,
    Lost,
    Metrics,
    Mode,
    Roster,
    Start,
    Stop,
    Tick,
    UavState,
    encode,
)
from zenswarm.params import steps_of
from zenswarm.sim_clock.clock import Advance, Finish, Lockstep, Realtime, recorder_lag_ticks

LEFT_GRACE_S = 0.5
"""How long a vanished token waits for the UAV's `Left` before the UAV counts as lost."""
STALL_TIMEOUT_S = 30.0
"""Lockstep: no progress for this long aborts the run (names the UAVs waited for)."""


class ClockError(ServiceError):
    """The run cannot proceed (the message names who is missing)."""


@dataclass
class ClockConfig:
    run_id: str
    connect: str
    uav_ids: list[str]
    dt: float
    t_max: float
    mode: Mode = "lockstep"
    rate: float = 1.0
    wait_for: list[str] = field(default_factory=list)  # other roles/ids, e.g. ["recorder/recorder"]
    roster: Roster | None = None  # the scenario's UAVs (`messages.Roster.of`): binds states to the run
    auth: Auth | None = None  # this service's credentials (`zenswarm.access`)
    recorder_lag: int | None = None  # lockstep, waiting for the recorder: ticks ahead of it it may run
    # (None: `recorder_lag_ticks` of the run's size)

    @property
    def total(self) -> int:
        """The last tick of a run that reaches t_max (`zenswarm.params.steps_of`)."""
        return steps_of(self.t_max, self.dt)

    @property
    def period(self) -> float:
        return self.dt / self.rate if self.mode == "realtime" else 0.0


@dataclass
class ClockReport:
    finish: Finish
    lost: dict[str, int]
    misses: dict[str, int]
    missed: int  # realtime: ticks sent before every live UAV had published the previous one
    rejected: int
    wall_s: float
    by_reason: str = ""  # ": reason n, ..." of the rejected messages


class ClockService:
    def __init__(self, cfg: ClockConfig) -> None:
        self.cfg = cfg
        self.inbox = Inbox(cfg.run_id, cfg.roster)
        self.tick_key = keys.tick(cfg.run_id)
        self.control_key = keys.control(cfg.run_id, "clock", CLOCK_ID)
        self._tick_seq = 0
        self._control_seq = 0
        self.recorder_lag = (
            (cfg.recorder_lag or recorder_lag_ticks(len(cfg.uav_ids)))
            if f"recorder/{RECORDER_ID}" in cfg.wait_for
            else None
        )
        self.machine: Lockstep | Realtime = (
            Lockstep(cfg.uav_ids, cfg.total, self.recorder_lag)
            if cfg.mode == "lockstep"
            else Realtime(cfg.uav_ids, cfg.total)
        )

    def _head(self, tick: int, seq: int) -> dict[str, object]:
        return {
            "v": SCHEMA_VERSION,
            "run_id": self.cfg.run_id,
            "sender": CLOCK_ID,
            "seq": seq,
            "tick": tick,
            "t": tick * self.cfg.dt,
        }

    def _control(
        self, bus: Bus, msg_type: type[Start | Stop | Lost | Lagging], tick: int, **fields: object
    ) -> None:
        msg = msg_type(**self._head(tick, self._control_seq), **fields)  # type: ignore[arg-type]
        self._control_seq += 1
        if isinstance(msg, Start):
            self.inbox.start(msg)
        bus.publish(self.control_key, encode(msg))

    def _tick(self, bus: Bus, adv: Advance) -> None:
        head = self._head(adv.tick, self._tick_seq)
        msg = Tick(**head, mode=self.cfg.mode, n_states=adv.n_states, cells=adv.cells)  # type: ignore[arg-type]
        self._tick_seq += 1
        self.inbox.advance(adv.tick)  # we do not hear our own ticks: the state window follows them
        bus.publish(self.tick_key, encode(msg))

    async def run(self) -> ClockReport:
        started = time.monotonic()
        cfg = self.cfg
        async with Bus(cfg.connect, auth=cfg.auth) as bus:
            # first: a query made right after declaring the liveliness watcher found no tokens
            await bus.refuse_live_run(cfg.run_id, ("clock", CLOCK_ID))
            sub = bus.subscribe(f"{keys.run_root(cfg.run_id)}/**", remote_only=True)
            alive = bus.watch_liveliness(keys.all_alive(cfg.run_id))
            bus.declare_token(keys.alive(cfg.run_id, "clock", CLOCK_ID))
            await self._wait_join(alive)
            started = time.monotonic()  # the rate is measured from Start, without the join wait
            self._control(
                bus,
                Start,
                0,
                mode=cfg.mode,
                dt=cfg.dt,
                t_max=cfg.t_max,
                uavs=list(cfg.uav_ids),
                period=cfg.period,
            )
            try:
                if isinstance(self.machine, Lockstep):
                    finish = await self._run_lockstep(bus, sub, alive, self.machine)
                else:
                    finish = await self._run_realtime(bus, sub, alive, self.machine)
            except BaseException:
                self._control(bus, Stop, self.machine.tick, reason="aborted")
                raise
            self._control(bus, Stop, finish.tick, reason=finish.reason)
        m = self.machine
        return ClockReport(
            finish,
            dict(m.lost),
            m.misses if isinstance(m, Realtime) else {},
            m.missed if isinstance(m, Realtime) else 0,
            self.inbox.n_rejected,
            time.monotonic() - started,
            "".join(
                f"{', ' if n else ': '}{r} {c}"
                for n, (r, c) in enumerate(sorted(self.inbox.rejected.items()))
            ),
        )

    async def _wait_join(self, alive: Subscription[Presence]) -> None:
        cfg = self.cfg
        need = {keys.alive(cfg.run_id, "uav", u) for u in cfg.uav_ids}
        need |= {f"{keys.run_root(cfg.run_id)}/alive/{w}" for w in cfg.wait_for}
        present: set[str] = set()
        patience = join_timeout_s(len(cfg.uav_ids))
        try:
            async with asyncio.timeout(patience):
                while not need <= present:
                    ev = await alive.next(patience)
                    if ev.key in need:  # (tokens of anyone else do not grow the set)
                        (present.add if ev.alive else present.discard)(ev.key)
        except TimeoutError:
            missing = sorted(k.rsplit("/", 2)[-2] + "/" + k.rsplit("/", 1)[-1] for k in need - present)
            raise ClockError(f"not joined after {patience:.0f} s: {', '.join(missing)}") from None

    def _on_sample(self, sample: Sample) -> None:
        msg = self.inbox.accept(sample.key, sample.payload)
        match msg:
            case UavState():
                self.machine.on_state(msg.sender, msg.tick, keys.last_chunks(sample.key, 3)[0])
            case Left():
                self.machine.on_left(msg.sender, msg.tick)
            case Metrics() if msg.sender == RECORDER_ID and isinstance(self.machine, Lockstep):
                self.machine.on_recorded(msg.tick)
            case _:
                pass

    async def _on_presence(self, bus: Bus, ev: Presence) -> None:
        parts = ev.key.rsplit("/", 2)
        m = self.machine
        if parts[-2:] == ["recorder", RECORDER_ID] and isinstance(m, Lockstep) and self.recorder_lag:
            if not ev.alive and m.recorder_lag is not None:  # a run is not held by a recorder that is gone
                print(
                    f"clock: the recorder's token vanished at tick {m.tick}; not waiting for it",
                    file=sys.stderr,
                )
            m.recorder_lag = self.recorder_lag if ev.alive else None
            if ev.alive:  # (a restarted recorder cannot hear what was sent before: it starts now)
                m.on_recorded(m.tick - 1)
            return
        if ev.alive or parts[-2] != "uav" or parts[-1] not in self.machine.live:
            return  # (a token of no live UAV costs no grace wait: the watcher handles them in turn)
        uav_id = parts[-1]
        # a UAV that left closes its session right after publishing `Left`; the token's removal
        # travels as a declaration and can overtake that message, so give it a moment to arrive
        await asyncio.sleep(LEFT_GRACE_S)
        if self.machine.on_lost(uav_id):
            tick = self.machine.tick
            print(f"clock: UAV {uav_id} lost at tick {tick} (liveliness token gone)", file=sys.stderr)
            self._control(bus, Lost, tick, uav_id=uav_id, reason="liveliness token gone")

    async def _run_lockstep(
        self, bus: Bus, sub: Subscription[Sample], alive: Subscription[Presence], m: Lockstep
    ) -> Finish:
        presence = asyncio.create_task(self._watch(bus, alive), name="clock.liveliness")
        loop = asyncio.get_running_loop()
        progress_at, progress_tick = loop.time(), -1
        try:
            while True:
                action = m.poll()
                while isinstance(action, Advance):
                    self._tick(bus, action)
                    action = m.poll()
                if m.finished is not None:  # (also when a loss, seen by the watcher, ended it)
                    return m.finished
                if m.tick != progress_tick:
                    progress_at, progress_tick = loop.time(), m.tick
                elif loop.time() - progress_at > STALL_TIMEOUT_S:
                    if m.waiting_for:
                        why = f"no state from {', '.join(sorted(m.waiting_for))}"
                    else:
                        why = f"the recorder has reported tick {m.recorded} complete, no later one,"
                    raise ClockError(f"stalled at tick {m.tick}: {why} for {STALL_TIMEOUT_S:.0f} s")
                try:
                    first = await sub.next(0.5)
                except TimeoutError:
                    continue
                for sample in [first, *sub.pending()]:
                    self._on_sample(sample)
        finally:
            presence.cancel()

    async def _watch(self, bus: Bus, alive: Subscription[Presence]) -> None:
        async for ev in alive:
            await self._on_presence(bus, ev)
            if isinstance(self.machine, Lockstep):
                # a loss may complete the current tick: wake the main loop with a poll
                action = self.machine.poll()
                while isinstance(action, Advance):
                    self._tick(bus, action)
                    action = self.machine.poll()

    async def _run_realtime(
        self, bus: Bus, sub: Subscription[Sample], alive: Subscription[Presence], m: Realtime
    ) -> Finish:
        loop = asyncio.get_running_loop()
        period = self.cfg.period
        t0 = loop.time()

        async def receive() -> None:
            async for sample in sub:
                self._on_sample(sample)

        async with asyncio.TaskGroup() as tg:
            receiver = tg.create_task(receive(), name="clock.receive")
            watcher = tg.create_task(self._watch(bus, alive), name="clock.liveliness")
            try:
                while True:
                    await asyncio.sleep(max(0.0, t0 + (m.tick + 1) * period - loop.time()))
                    action = m.advance()
                    if isinstance(action, Finish):
                        return action
                    if action.lagging:
                        self._control(bus, Lagging, action.tick, uav_ids=list(action.lagging))
                    self._tick(bus, action)
            finally:
                receiver.cancel()
                watcher.cancel()


async def run_clock(cfg: ClockConfig, *, watch_parent: bool = False) -> int:
    """Drive one run; exit code 0, or 1 if a UAV was lost or the run could not finish."""

    async def body() -> int:
        report = await ClockService(cfg).run()
        f = report.finish
        rate = f.tick / report.wall_s if report.wall_s > 0 else 0.0
        lost = ", ".join(f"{u} (tick {t})" for u, t in sorted(report.lost.items())) or "none"
        late = sum(report.misses.values())
        missed = (
            f"missed ticks: {report.missed} of {f.tick} (sent before every live UAV had published the "
            f"previous tick; UAV-ticks late: {late}); "
            if cfg.mode == "realtime"
            else ""
        )
        print(
            f"clock: {cfg.mode} run ended after tick {f.tick} ({f.reason}); {report.wall_s:.1f} s wall, "
            f"{rate:.1f} ticks/s; lost: {lost}; {missed}"
            f"rejected messages: {report.rejected}{report.by_reason}",
            file=sys.stderr,
        )
        return 1 if report.lost else 0

    return await run_service("clock", body, watch_parent=watch_parent)
