"""Clocks: one per run, in integer nanoseconds.

Live runs use :class:`MonotonicClock` (UTC at start, advancing with the monotonic clock, so
stamps are real UTC and never jump); simulations and tests use :class:`SimClock`, which
only moves when told to.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Anything that tells the run's time.

    Attributes:
        realtime: Whether it follows real time (else waiting on it costs nothing).
    """

    realtime: bool

    def now_ns(self) -> int:
        """Current time [ns], UTC-based."""
        ...

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Return at ``deadline_ns`` (at once if it has passed)."""
        ...


class MonotonicClock:
    """UTC time at construction plus the monotonic time elapsed since."""

    realtime = True

    def __init__(self) -> None:
        self._utc0_ns = time.time_ns()
        self._mono0_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._utc0_ns + (time.monotonic_ns() - self._mono0_ns)

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Sleep until ``deadline_ns`` on this clock (returns at once if it has passed)."""
        remaining = deadline_ns - self.now_ns()
        if remaining > 0:
            time.sleep(remaining / 1e9)


class SimClock:
    """A clock that advances only when told, starting at a real UTC time.

    Args:
        start_ns: Start time [ns]; the current UTC time when omitted, so that logs of
            simulations carry real dates.
    """

    realtime = False

    def __init__(self, start_ns: int | None = None):
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self._now_ns = self.start_ns

    def now_ns(self) -> int:
        return self._now_ns

    def advance_ns(self, dt_ns: int) -> None:
        """Move time forward by ``dt_ns`` (>= 0)."""
        if dt_ns < 0:
            raise ValueError("a clock never goes back")
        self._now_ns += int(dt_ns)

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Jump to ``deadline_ns`` if it lies ahead."""
        self._now_ns = max(self._now_ns, int(deadline_ns))
