"""qi calls of the NAOqi backend: the record of every call, and calls left in flight.

A control tick never waits on the robot: its reads and commands are started as asynchronous
qi calls and collected on a later tick. :class:`CallInFlight` is one such call; the
:class:`CallLog` keeps every call's latency for the trial log and the summary, from any
thread (the background monitor calls too).
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class NaoqiCallRecord:
    """One qi call the backend made.

    Attributes:
        stamp_ns: When the call was issued [ns], on the backend's clock.
        method: "Service.method", for instance "ALMotion.setAngles".
        latency_s: Time until the reply arrived, or until the call was given up [s].
        ok: False when the call failed or missed its deadline.
    """

    stamp_ns: int
    method: str
    latency_s: float
    ok: bool


@dataclass(frozen=True)
class LatencySummary:
    """Latency statistics of one qi method.

    Attributes:
        count: Calls made.
        median_s: Median latency [s].
        p95_s: 95th percentile latency [s].
        max_s: Largest latency [s].
        failures: Calls that failed or missed their deadline.
    """

    count: int
    median_s: float
    p95_s: float
    max_s: float
    failures: int


class CallLog:
    """Latency records of qi calls, safe to append to from several threads."""

    #: Records kept when nobody drains them (the newest half survives a trim).
    MAX_RECORDS = 100_000

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._records: list[NaoqiCallRecord] = []
        self._latencies_s: dict[str, collections.deque[float]] = {}
        self._failures: collections.Counter[str] = collections.Counter()

    def add(self, method: str, stamp_ns: int, latency_s: float, ok: bool) -> None:
        """Record one finished (or given-up) call."""
        with self._lock:
            self._records.append(NaoqiCallRecord(stamp_ns=stamp_ns, method=method, latency_s=latency_s, ok=ok))
            if len(self._records) > self.MAX_RECORDS:
                del self._records[: self.MAX_RECORDS // 2]
            self._latencies_s.setdefault(method, collections.deque(maxlen=self.MAX_RECORDS)).append(latency_s)
            if not ok:
                self._failures[method] += 1

    def drain(self) -> list[NaoqiCallRecord]:
        """The records since the last drain, oldest first."""
        with self._lock:
            records, self._records = self._records, []
        return records

    def latencies_s(self, method: str) -> np.ndarray:
        """Latencies [s] of the recent calls of ``method``."""
        with self._lock:
            return np.array(self._latencies_s.get(method, ()), dtype=float)

    def summary(self) -> dict[str, LatencySummary]:
        """Latency statistics per method, over the recent calls."""
        with self._lock:
            latencies = {method: np.array(values, dtype=float) for method, values in self._latencies_s.items()}
            failures = dict(self._failures)
        return {
            method: LatencySummary(
                count=len(values),
                median_s=float(np.median(values)),
                p95_s=float(np.percentile(values, 95)),
                max_s=float(values.max()),
                failures=int(failures.get(method, 0)),
            )
            for method, values in latencies.items()
            if values.size
        }


class CallInFlight:
    """An asynchronous qi call, issued and not yet collected.

    The reply's arrival is stamped by a callback on qi's thread, so that a reading collected
    a tick later still carries the instant it was measured at.

    Args:
        method: "Service.method".
        future: The qi future of the call.
        stamp_ns: When it was issued [ns], on the backend's clock.
        deadline_s: The reply is on time when it arrives within this [s].
        clock_ns: The backend's clock.
    """

    def __init__(self, method: str, future: Any, stamp_ns: int, deadline_s: float, clock_ns) -> None:
        self.method = method
        self.future = future
        self.stamp_ns = stamp_ns
        self.deadline_s = deadline_s
        self._issued_perf_ns = time.perf_counter_ns()
        self._clock_ns = clock_ns
        self.replied_ns: int | None = None
        self.latency_s: float | None = None
        future.addCallback(self._on_reply)

    def _on_reply(self, _future: Any) -> None:
        # on a qi thread: only stamp
        self.latency_s = (time.perf_counter_ns() - self._issued_perf_ns) * 1e-9
        self.replied_ns = self._clock_ns()

    @property
    def finished(self) -> bool:
        """Whether the reply (or an error) arrived."""
        if not self.future.isFinished():
            return False
        if self.latency_s is None:
            # the future can report finished before qi has run the callback: stamp it now
            # (a bound: the reply came no later)
            self._on_reply(self.future)
        return True

    def age_s(self) -> float:
        """Time since the call was issued [s]."""
        return (time.perf_counter_ns() - self._issued_perf_ns) * 1e-9

    def overdue(self) -> bool:
        """Still waiting past its deadline."""
        return not self.finished and self.age_s() > self.deadline_s

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for the reply; whether it arrived."""
        if not self.finished and timeout_s > 0.0:
            self.future.wait(max(1, int(timeout_s * 1000)))
        return self.finished

    def on_time(self) -> bool:
        """Finished without error within its deadline."""
        return self.finished and not self.future.hasError() and self.latency_s is not None and self.latency_s <= self.deadline_s
