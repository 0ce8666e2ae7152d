"""Progress of a long command: a tqdm bar on a terminal, plain lines in a log.

On a terminal `Progress` is a tqdm bar. Anywhere else (a pipe, a file, CI), where tqdm prints
nothing useful, it prints a line `label: done/total unit (pct %), elapsed s[, status]` whenever
another `every_pct` percent is done or `every_s` seconds have passed, and one at the end. A run that
ends before its budget (every swarm arrived) calls `finish(done)`: the total becomes what was done,
so the bar ends at 100 %; `phase("writing outputs")` then says what the command does next.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import Any, Self, TextIO

EVERY_S = 10.0
EVERY_PCT = 10.0


class Progress:
    """Progress of `total` units (see the module docstring); `enabled=False` shows nothing."""

    def __init__(
        self,
        total: int,
        *,
        label: str,
        unit: str,
        done: int = 0,
        stream: TextIO | None = None,
        every_s: float = EVERY_S,
        every_pct: float = EVERY_PCT,
        enabled: bool = True,
        tty: bool | None = None,
    ) -> None:
        self.stream = stream or sys.stderr
        self.total, self.done = total, done
        self.label, self.unit = label, unit
        self.every_s, self.every_pct = every_s, every_pct
        self.enabled = enabled
        self.status = ""
        self.t0 = time.monotonic()
        self._last_t = self.t0
        self._last_pct = self._pct()
        self.bar: Any = None
        on_tty = self.stream.isatty() if tty is None else tty
        if enabled and on_tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit=unit, desc=label, leave=False, file=self.stream)

    def _pct(self) -> float:
        return 100.0 * self.done / self.total if self.total > 0 else 100.0

    def update(self, n: int = 1) -> None:
        """`n` more units done."""
        self.moved_to(self.done + n)

    def moved_to(self, done: int) -> None:
        """`done` units done in all (never backwards)."""
        if done <= self.done:
            return
        step, self.done = done - self.done, done
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(step)
            return
        now = time.monotonic()
        if now - self._last_t >= self.every_s or self._pct() - self._last_pct >= self.every_pct:
            self.line()

    def describe(self, status: str) -> None:
        """What the command is doing (shown beside the count)."""
        self.status = status
        if self.bar is not None:
            self.bar.set_postfix_str(status, refresh=False)

    def finish(self, done: int | None = None) -> None:
        """The work ended after `done` units (default: as counted): that is its true total."""
        self.total = self.done if done is None else done
        self.done = self.total
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.n = self.total
            self.bar.refresh()

    def phase(self, what: str) -> None:
        """The command moved on to `what` (e.g. "writing outputs"): said at once."""
        self.describe(what)
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.refresh()
        else:
            self.line()

    def line(self) -> None:
        self._last_t, self._last_pct = time.monotonic(), self._pct()
        pct = f" ({self._pct():.0f} %)" if self.total > 0 else ""
        status = f", {self.status}" if self.status else ""
        elapsed = time.monotonic() - self.t0
        text = f"{self.label}: {self.done}/{self.total} {self.unit}{pct}, {elapsed:.0f} s{status}"
        print(text, file=self.stream, flush=True)

    def close(self, status: str = "done") -> None:
        """End the bar (a log gets a last line, with `status`)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.enabled:
            self.status = status
            self.line()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close("done" if exc_type is None else "stopped")
