"""Injected link faults of the emulator: slow replies and a stalled link.

A delayed reply never sleeps in a qi handler: the call takes effect at once and its result is
returned as a qi future that completes later (see :mod:`nao_lab.naoqi.services` for why).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any


class LinkFaults:
    """The delays injected into the ALMotion, ALMemory and DCM replies; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._reply_delay_s = 0.0
        self._next_reply_delays: list[float] = []
        self._stall_until_s = -math.inf

    def set_reply_delay(self, delay_s: float) -> None:
        """Delay every reply by ``delay_s`` [s] (a slow link; 0 ends it)."""
        with self._lock:
            self._reply_delay_s = max(0.0, float(delay_s))

    def delay_next_replies(self, delay_s: float, count: int = 1) -> None:
        """Delay only the next ``count`` replies by ``delay_s`` [s]."""
        with self._lock:
            self._next_reply_delays.extend([max(0.0, float(delay_s))] * max(0, int(count)))

    def stall(self, duration_s: float) -> None:
        """Every reply until ``duration_s`` [s] from now waits until then."""
        with self._lock:
            self._stall_until_s = max(self._stall_until_s, time.monotonic() + max(0.0, float(duration_s)))

    def take_reply_delay(self) -> float:
        """The delay of the reply now being made [s]; takes one of the next-reply delays."""
        with self._lock:
            delay_s = self._reply_delay_s
            if self._next_reply_delays:
                delay_s = max(delay_s, self._next_reply_delays.pop(0))
            return max(delay_s, self._stall_until_s - time.monotonic())


def late_reply(qi: Any, value: Any, error: BaseException | None, delay_s: float) -> Any:
    """A qi future that completes with ``value`` (or fails with ``error``) in ``delay_s``."""

    def reply() -> Any:
        if error is not None:
            raise error
        return value

    return qi.runAsync(reply, delay=max(1, int(delay_s * 1e6)))
