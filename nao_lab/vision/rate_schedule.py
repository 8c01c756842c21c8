"""Which frames of a stream get a job done at a lower rate (encoding, a camera check)."""

from __future__ import annotations


class RateSchedule:
    """The first frame at or after each instant of a 1/rate grid.

    Args:
        rate_hz: Frames per second to pick [Hz] (0: none).
    """

    def __init__(self, rate_hz: float):
        self.period_ns = int(1e9 / rate_hz) if rate_hz > 0 else 0
        self._next_ns: int | None = None

    def due(self, stamp_ns: int) -> bool:
        """Whether the frame stamped ``stamp_ns`` is picked (the grid starts at the first frame)."""
        if self.period_ns <= 0:
            return False
        if self._next_ns is None:
            self._next_ns = stamp_ns
        if stamp_ns < self._next_ns:
            return False
        # the next instant of the grid, not one period after this frame: at 30 fps a 10 Hz
        # rate takes every third frame (stamp + period would take every fourth, 7.5 Hz)
        self._next_ns += self.period_ns * ((stamp_ns - self._next_ns) // self.period_ns + 1)
        return True
