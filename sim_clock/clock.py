"""The clock's pure state machines (no I/O, no wall time).

`Lockstep`: tick 0 is the Start; tick k+1 is issued only when every live UAV has published its
tick-k state or left. A UAV that announces `Left` at tick k is removed from the wait set of tick
k; a lost UAV (liveliness gone) is removed at once. The run finishes after tick `total` or when
no UAV is left. With a recorder to keep up with (`recorder_lag`), the run also waits while it is
more than that many ticks ahead of the recorder's last complete tick: a recorder short of CPU slows
the run instead of falling behind until the router drops its link (and what it had not recorded).

`Realtime`: the shell calls `advance()` every dt/rate wall seconds; the machine reports which
live UAVs had not yet published the previous tick (they decide late or from stale states). A
*missed tick* is a tick sent while at least one live UAV had not published the previous one:
`missed` counts them (at most the run's ticks); `misses` counts, per UAV, the ticks it was late for.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Advance:
    """Send `Tick(tick)`; `n_states` UAV states of tick-1 were received (`cells`: by cell)."""

    tick: int
    n_states: int
    lagging: tuple[str, ...] = ()
    cells: dict[str, int] = field(default_factory=dict, compare=False)  # (tested on its own)


@dataclass(frozen=True, slots=True)
class Finish:
    """The run is over after `tick` (`reason`: 't_max' or 'all_left')."""

    tick: int
    reason: str


@dataclass
class _Membership:
    live: set[str]
    total: int
    tick: int = 0  # the tick the UAVs were last asked to produce
    reported: set[str] = field(default_factory=set)  # live UAVs that published `tick`
    cell: dict[str, str] = field(default_factory=dict)  # the cell chunk of each reported state
    left: dict[str, int] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    finished: Finish | None = None

    def on_state(self, uav_id: str, tick: int, cell: str = "") -> None:
        if uav_id in self.live and tick == self.tick:
            self.reported.add(uav_id)
            self.cell[uav_id] = cell

    def _cells(self) -> dict[str, int]:
        """How many reported states each cell holds (then forgets the cells)."""
        counts: dict[str, int] = {}
        for uav_id in self.reported:
            cell = self.cell.get(uav_id, "")
            counts[cell] = counts.get(cell, 0) + 1
        self.cell = {}
        return counts

    def on_left(self, uav_id: str, tick: int) -> None:
        if uav_id in self.live:
            self.live.discard(uav_id)
            self.reported.discard(uav_id)
            self.left[uav_id] = tick

    def on_lost(self, uav_id: str) -> bool:
        """True if `uav_id` was live (it is now removed)."""
        if uav_id not in self.live:
            return False
        self.live.discard(uav_id)
        self.reported.discard(uav_id)
        self.lost[uav_id] = self.tick
        return True

    def _finish_if_over(self) -> Finish | None:
        if self.finished is None:
            if not self.live:
                self.finished = Finish(self.tick, "all_left")
            elif self.tick >= self.total and self.reported >= self.live:
                self.finished = Finish(self.tick, "t_max")
        return self.finished


RECORDER_LAG_STATES = 4096
"""Lockstep: how many UAV states the run may be ahead of the recorder (`recorder_lag_ticks`)."""
RECORDER_LAG_MIN_TICKS = 8


def recorder_lag_ticks(n_uavs: int) -> int:
    """Ticks a lockstep run of `n_uavs` may be ahead of its recorder: `RECORDER_LAG_STATES` states,
    at least `RECORDER_LAG_MIN_TICKS` ticks (several of the recorder's progress reports, which come
    every 0.25 s, at any tick rate this machine reaches)."""
    return max(RECORDER_LAG_MIN_TICKS, RECORDER_LAG_STATES // max(1, n_uavs))


class Lockstep(_Membership):
    """Issue tick k+1 only once every live UAV published tick k (or left / was lost), and, with a
    `recorder_lag`, once the recorder completed tick k − `recorder_lag` (`on_recorded`)."""

    def __init__(self, uav_ids: list[str], total: int, recorder_lag: int | None = None) -> None:
        super().__init__(live=set(uav_ids), total=total)
        self.recorder_lag = recorder_lag  # None: no recorder to keep up with
        self.recorded = -1  # the recorder's last complete tick, as it reported

    @property
    def waiting_for(self) -> set[str]:
        return self.live - self.reported

    @property
    def held_by_recorder(self) -> bool:
        """The current tick is more than `recorder_lag` ticks ahead of the recorder."""
        return self.recorder_lag is not None and self.tick - self.recorded > self.recorder_lag

    def on_recorded(self, tick: int) -> None:
        """The recorder reported tick `tick` complete."""
        self.recorded = max(self.recorded, tick)

    def poll(self) -> Advance | Finish | None:
        """The next action, if the current tick is complete (and the recorder close enough)."""
        if self.finished is not None:
            return None
        if len(self.reported) < len(self.live) or self.held_by_recorder:  # (reported ⊆ live: O(1))
            return None
        over = self._finish_if_over()
        if over is not None:
            return over
        n_states = len(self.reported)
        cells = self._cells()
        self.tick += 1
        self.reported = set()
        return Advance(self.tick, n_states, cells=cells)


class Realtime(_Membership):
    """Tick on a wall-clock schedule; report UAVs that had not published the previous tick."""

    def __init__(self, uav_ids: list[str], total: int) -> None:
        super().__init__(live=set(uav_ids), total=total)
        self.misses: dict[str, int] = {}  # per UAV: ticks sent before it had published the previous one
        self.missed = 0  # ticks sent before every live UAV had published the previous one

    def advance(self) -> Advance | Finish:
        """Called at each period: the next tick, or the end of the run."""
        if self.finished is not None:
            return self.finished
        if not self.live or self.tick >= self.total:
            self.finished = Finish(self.tick, "all_left" if not self.live else "t_max")
            return self.finished
        lagging = tuple(sorted(self.live - self.reported))
        self.missed += bool(lagging)
        for uav_id in lagging:
            self.misses[uav_id] = self.misses.get(uav_id, 0) + 1
        n_states = len(self.reported)
        self.cell = {}
        self.tick += 1
        self.reported = set()
        return Advance(self.tick, n_states, lagging)
