"""Whether a live trial's vision keeps up, and, when it does not, whether it was starved.

Two questions, asked by the runner:

* **Is the trial degraded?** Every few seconds (a window), the share of the camera's frames
  processed and the share of ticks with the base estimate lost so far, against the config's
  thresholds (:func:`nao_lab.trial.metrics.degraded_reasons`): the progress line, the
  dashboard and the summary say "degraded" with the numbers.
* **Was vision starved, or blind?** A stance tag unseen for seconds, or no frame at all, is a
  view or a camera problem only when vision was doing its work. When the frames went
  unprocessed and the machine was busy (other programs took the cores), the abort is
  ``vision_starved``, and says the share of frames processed and the machine's load at the
  time, not the lighting.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from nao_lab.priorities import REALTIME_HINT
from nao_lab.trial.metrics import degraded_reasons

#: A machine at least this busy (all cores, over the last window) is a loaded one.
BUSY_SHARE = 0.85


@dataclass(frozen=True)
class CpuSample:
    """The system's CPU time counters (/proc/stat's first line) [jiffies]."""

    busy: int
    total: int


def read_cpu() -> CpuSample | None:
    """The system's CPU counters now (None where /proc/stat is not there)."""
    try:
        with open("/proc/stat") as stat:
            fields = [int(v) for v in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return CpuSample(sum(fields[:8]) - idle, sum(fields[:8]))


def busy_share(earlier: CpuSample | None, later: CpuSample | None) -> float | None:
    """The share of all cores' time spent busy between two samples (None: unknown)."""
    if earlier is None or later is None or later.total <= earlier.total:
        return None
    return (later.busy - earlier.busy) / (later.total - earlier.total)


class VisionHealth:
    """The frames a live trial's vision processed, by window, and what they say.

    Args:
        window_s: Length of a window [s].
        min_frame_share: Below this share of frames processed, the trial is degraded.
        max_lost_tick_share: Above this share of ticks lost, the trial is degraded.
    """

    def __init__(self, window_s: float, min_frame_share: float, max_lost_tick_share: float):
        self.window_ns = int(window_s * 1e9)
        self.min_frame_share = min_frame_share
        self.max_lost_tick_share = max_lost_tick_share
        self._start = (0, 0, 0)  # window start [ns], captured, processed
        self._cpu = read_cpu()
        #: The last full window's share of frames processed (None before one ended).
        self.frame_share: float | None = None
        #: Why the trial runs degraded now (empty: it does not).
        self.reasons: tuple[str, ...] = ()
        #: The last full window's busy share of the cores (None: unknown).
        self.cpu_busy: float | None = None

    def start(self, now_ns: int, captured: int, processed: int) -> None:
        """The walk starts: count from here."""
        self._start = (now_ns, captured, processed)
        self._cpu = read_cpu()

    def update(self, now_ns: int, captured: int, processed: int, ticks: int, lost_ticks: int) -> tuple[int, int] | None:
        """Once per tick: at a window's end, its (captured, processed) counts, else None."""
        start_ns, captured0, processed0 = self._start
        if now_ns - start_ns < self.window_ns:
            return None
        window = (captured - captured0, processed - processed0)
        cpu = read_cpu()
        self.cpu_busy = busy_share(self._cpu, cpu)
        self._start, self._cpu = (now_ns, captured, processed), cpu
        if window[0] > 0:
            self.frame_share = window[1] / window[0]
        self.reasons = tuple(degraded_reasons(window[0], window[1], ticks, lost_ticks, self.min_frame_share, self.max_lost_tick_share))
        return window

    def starved(self, now_ns: int, captured: int, processed: int, lagging: bool) -> str | None:
        """Why vision was starved of the CPU, for an abort's message; None when it was not
        (it processed its frames, or the machine was not busy: then the view or the camera is
        to blame).

        Args:
            now_ns: Now, on the run's clock [ns].
            captured, processed: The vision's frame counters now.
            lagging: The vision worker says it is behind (its last results came late).
        """
        start_ns, captured0, processed0 = self._start
        window_captured, window_processed = captured - captured0, processed - processed0
        share = window_processed / window_captured if window_captured > 0 else None
        busy = busy_share(self._cpu, read_cpu())
        if busy is None:
            busy = self.cpu_busy
        few_frames = share is not None and share < self.min_frame_share
        loaded = busy is not None and busy >= BUSY_SHARE
        if not (few_frames or (lagging and loaded) or (window_processed == 0 and loaded)):
            return None
        seconds = max(now_ns - start_ns, 1) * 1e-9
        frames = (f"it processed {window_processed} of {window_captured} camera frames ({100 * share:.0f} %)" if share is not None
                  else f"it processed {window_processed} frames")  # fmt: skip
        load = _load_words(busy)
        return (f"vision starved of the CPU: {frames} in the last {seconds:.1f} s, {load}; close other programs (a browser "
                f"on this machine costs the most: open the dashboard's light mode, or on another computer), or {REALTIME_HINT}")  # fmt: skip


def _load_words(busy: float | None) -> str:
    cores = os.cpu_count() or 1
    try:
        load1 = os.getloadavg()[0]
        average = f"load average {load1:.1f} on {cores} cores"
    except (OSError, AttributeError):
        average = f"{cores} cores"
    return average if busy is None else f"the cores {100 * busy:.0f} % busy, {average}"
