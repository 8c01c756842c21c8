"""Whether a live trial's vision keeps up, and, when it does not, whether it was starved.

Two questions, asked by the runner:

* **Is the trial degraded?** Every few seconds (a window), the share of the camera's frames
  processed and the share of ticks with the base estimate lost so far, against the config's
  thresholds (:func:`nao_lab.trial.metrics.degraded_reasons`): the progress line, the
  dashboard and the summary say "degraded" with the numbers.
* **Was vision starved, or blind?** A stance tag unseen for seconds, or no frame at all, is a
  view or a camera problem only when vision was free to do its work. Vision was starved when
  it fell behind while it went without the CPU: it used less than :data:`WORKING_SHARE` of a
  core and the cores it may run on were busy with other work, or it hardly ran at all (under
  :data:`STALLED_SHARE` of a core, under half of the frames: a worker that got no CPU,
  whatever the reason). Then the abort is ``vision_starved`` and
  says the share of frames processed, the worker's share of a core and the load, not the
  lighting. A worker with an idle core beside it was not starved: a robot that walked out of
  the view leaves it searching whole frames, a few of which it skips.

The worker's CPU time and its cores come from /proc where it is a process of its own; where
they are not known (vision in the trial's own process), a busy machine stands for them.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Collection
from dataclasses import dataclass

from nao_lab.priorities import REALTIME_HINT
from nao_lab.trial.metrics import degraded_reasons

#: Cores at least this busy (those vision may run on, over the window) are loaded ones.
BUSY_SHARE = 0.85
#: A vision worker that used at least this share of one core over the window had the CPU:
#: it was slow at its work, not kept from it (a worker at work uses one core or more).
WORKING_SHARE = 0.8
#: A vision worker that used less than this share of one core and processed under half its
#: frames hardly ran at all (stopped, or kept from the CPU): whatever the load, it was not
#: the view (a blind worker searches its frames: 40-50 % of a core, 80 % of the frames).
STALLED_SHARE = 0.2
#: A span shorter than this measures the worker's CPU too coarsely (the kernel counts in
#: 10 ms ticks): the last full window's figures stand for it [ns].
MIN_CPU_WINDOW_NS = 1_000_000_000
#: How often the counters are sampled for :meth:`VisionHealth.starved`'s span [ns] (each
#: sample reads /proc three times: ~50 us).
SAMPLE_PERIOD_NS = 250_000_000
_CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


@dataclass(frozen=True)
class CpuSample:
    """CPU time counters of some cores (/proc/stat) [jiffies]."""

    busy: int
    total: int


def read_cpu(cores: Collection[int] | None = None) -> CpuSample | None:
    """The CPU counters now of ``cores`` (None: all), or None where /proc/stat is not there."""
    lines = []
    try:
        with open("/proc/stat") as stat:
            for line in stat:
                name = line.split(maxsplit=1)[0]
                if not name.startswith("cpu"):
                    break  # the cores' lines come first
                if (cores is None and name == "cpu") or (cores is not None and name[3:].isdigit() and int(name[3:]) in cores):
                    lines.append([int(v) for v in line.split()[1:]])
    except (OSError, ValueError, IndexError):
        return None
    if not lines:
        return None
    busy = total = 0
    for fields in lines:
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        total += sum(fields[:8])
        busy += sum(fields[:8]) - idle
    return CpuSample(busy, total)


def process_cores(pid: int | None) -> frozenset[int] | None:
    """The cores a process may run on (None: unknown)."""
    if pid is None:
        return None
    try:
        return frozenset(os.sched_getaffinity(pid))
    except (OSError, AttributeError):
        return None


def process_cpu_s(pid: int | None) -> float | None:
    """The CPU time a process has used so far, all its threads [s] (None: unknown)."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/stat", "rb") as stat:
            data = stat.read()
    except OSError:
        return None
    # the command name (field 2) is in parentheses and may hold spaces: split after it
    fields = data[data.rindex(b")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS_PER_S


def busy_share(earlier: CpuSample | None, later: CpuSample | None) -> float | None:
    """The share of the cores' time spent busy between two samples (None: unknown)."""
    if earlier is None or later is None or later.total <= earlier.total:
        return None
    return (later.busy - earlier.busy) / (later.total - earlier.total)


@dataclass(frozen=True)
class _Reading:
    """The counters at one instant."""

    now_ns: int
    captured: int
    processed: int
    cpu: CpuSample | None  # the cores vision may run on (all, where unknown)
    vision_cpu_s: float | None  # the worker's CPU time so far [s]


class VisionHealth:
    """The frames a live trial's vision processed, by window, and what they say.

    Args:
        window_s: Length of a window [s].
        min_frame_share: Below this share of frames processed, the trial is degraded.
        max_lost_tick_share: Above this share of ticks lost, the trial is degraded.
        vision_pid: The vision worker's process id now, or None where vision runs in the
            trial's own process (then its CPU time is not its own).
    """

    def __init__(self, window_s: float, min_frame_share: float, max_lost_tick_share: float, vision_pid: Callable[[], int | None] = lambda: None):
        self.window_ns = int(window_s * 1e9)
        self.min_frame_share = min_frame_share
        self.max_lost_tick_share = max_lost_tick_share
        self._vision_pid = vision_pid
        self._window = self._read(0, 0, 0)  # the window's start
        # the readings of the last window and a half, one per SAMPLE_PERIOD_NS, oldest first
        self._history: deque[_Reading] = deque([self._window], maxlen=int(1.5 * self.window_ns / SAMPLE_PERIOD_NS) + 2)
        #: The last full window's share of frames processed (None before one ended).
        self.frame_share: float | None = None
        #: Why the trial runs degraded now (empty: it does not).
        self.reasons: tuple[str, ...] = ()
        #: The last full window's busy share of vision's cores (None: unknown).
        self.cpu_busy: float | None = None
        #: The last full window's vision CPU time per second, 1.0 = one core (None: unknown).
        self.vision_core_share: float | None = None

    def _read(self, now_ns: int, captured: int, processed: int) -> _Reading:
        pid = self._vision_pid()
        return _Reading(now_ns, captured, processed, read_cpu(process_cores(pid)), process_cpu_s(pid))

    def start(self, now_ns: int, captured: int, processed: int) -> None:
        """The walk starts: count from here."""
        self._window = self._read(now_ns, captured, processed)
        self._history.clear()
        self._history.append(self._window)

    def update(self, now_ns: int, captured: int, processed: int, ticks: int, lost_ticks: int) -> tuple[int, int] | None:
        """Once per tick: at a window's end, its (captured, processed) counts, else None."""
        if now_ns - self._history[-1].now_ns >= SAMPLE_PERIOD_NS:
            self._history.append(self._read(now_ns, captured, processed))
        start = self._window
        if now_ns - start.now_ns < self.window_ns:
            return None
        window = (captured - start.captured, processed - start.processed)
        reading = self._history[-1] if self._history[-1].now_ns == now_ns else self._read(now_ns, captured, processed)
        self.cpu_busy = busy_share(start.cpu, reading.cpu)
        self.vision_core_share = _per_second(start.vision_cpu_s, reading.vision_cpu_s, now_ns - start.now_ns)
        self._window = reading
        if window[0] > 0:
            self.frame_share = window[1] / window[0]
        self.reasons = tuple(degraded_reasons(window[0], window[1], ticks, lost_ticks, self.min_frame_share, self.max_lost_tick_share))
        return window

    def starved(self, now_ns: int, captured: int, processed: int, lagging: bool, span_s: float | None = None) -> str | None:
        """Why vision was starved of the CPU, for an abort's message; None when it was not
        (it processed its frames, or it was free to run and only slow or blind: then the
        view or the camera is to blame).

        Args:
            now_ns: Now, on the run's clock [ns].
            captured, processed: The vision's frame counters now.
            lagging: The vision worker says it is behind (its last results came late).
            span_s: Over how long [s]: the abort's own (a tag's timeout), else the window so far.
        """
        start = self._window if span_s is None else self._reading_before(now_ns - int(span_s * 1e9))
        window_captured, window_processed = captured - start.captured, processed - start.processed
        share = window_processed / window_captured if window_captured > 0 else None
        reading, short = self._read(now_ns, captured, processed), now_ns - start.now_ns < MIN_CPU_WINDOW_NS
        busy = busy_share(start.cpu, reading.cpu)
        core = _per_second(start.vision_cpu_s, reading.vision_cpu_s, now_ns - start.now_ns)
        if busy is None or short:
            busy = self.cpu_busy if self.cpu_busy is not None else busy
        if core is None or short:
            core = self.vision_core_share if self.vision_core_share is not None else core
        behind = (share is not None and share < self.min_frame_share) or lagging or window_processed == 0
        loaded = busy is not None and busy >= BUSY_SHARE
        if core is None:  # the worker's own CPU time is not known: a busy machine stands for it
            kept_from_cpu = loaded
        else:  # it went short of the CPU while its cores were busy, or it hardly ran at all
            barely_ran = core < STALLED_SHARE and (share is None or share < 0.5)
            kept_from_cpu = core < WORKING_SHARE and (loaded or barely_ran)
        if not (behind and kept_from_cpu):
            return None
        seconds = max(now_ns - start.now_ns, 1) * 1e-9
        frames = (
            f"it processed {window_processed} of {window_captured} camera frames ({100 * share:.0f} %)"
            if share is not None
            else f"it processed {window_processed} frames"
        )
        had = f"with {100 * core:.0f} % of a core, " if core is not None else ""
        return (
            f"vision starved of the CPU: {frames} in the last {seconds:.1f} s, {had}{_load_words(busy)}; close other programs "
            f"(a browser on this machine costs the most: open the dashboard's light mode, or on another computer), or {REALTIME_HINT}"
        )

    def _reading_before(self, then_ns: int) -> _Reading:
        """The newest reading at or before ``then_ns`` (the oldest one kept, if none is)."""
        chosen = self._history[0]
        for reading in self._history:
            if reading.now_ns > then_ns:
                break
            chosen = reading
        return chosen


def _per_second(earlier_s: float | None, later_s: float | None, wall_ns: int) -> float | None:
    """CPU seconds per second of wall time between two readings (None: unknown)."""
    if earlier_s is None or later_s is None or wall_ns <= 0:
        return None
    return (later_s - earlier_s) / (wall_ns * 1e-9)


def _load_words(busy: float | None) -> str:
    cores = os.cpu_count() or 1
    try:
        load1 = os.getloadavg()[0]
        average = f"load average {load1:.1f} on {cores} cores"
    except (OSError, AttributeError):
        average = f"{cores} cores"
    return average if busy is None else f"its cores {100 * busy:.0f} % busy, {average}"
