"""How long before its tick a driven camera (the synthetic one) captures: the capture lead.

A frame captured ``lead`` before a control tick is used by that tick if its render and
detection are done by then; else it waits a whole period more (20 ms at 50 Hz). A fixed lead
is right on one machine only: where render plus detection take longer than it (a slower
laptop, a browser on the other core), every frame misses its tick, and the frame-to-command
latency doubles; where they take much less, every frame is older than it needs to be.

So the lead follows the measured capture-to-result time of the frames (the vision worker
stamps when each result was ready, on the run's clock): the median of the recent ones plus a
margin, within bounds. A tick looks for its frames only after it has read the robot's
joints: that time is the frame's too, and the lead is shorter by the least of it. A frame that
is not ready then is waited for, briefly (:func:`frame_wait_s`): the tick's command goes
out when it is, so that a slow frame costs its tick's command a few ms, not a whole period,
and the lead need not cover the slow tail (a high percentile would make every frame as old
as the slowest). In simulated time a frame is processed at its capture, and the lead stays as
set.
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: Recent frames the lead is taken from (5 s at 30 fps): long enough for its percentile to
#: mean something, short enough to follow a browser opening on the other core.
WINDOW_FRAMES = 150
#: Frames measured before the lead moves from its initial value.
MIN_FRAMES = 15
#: The percentile of the capture-to-result times the lead covers: the median. A frame not
#: ready when its tick looks is waited for (:func:`frame_wait_s`): it costs the tick's
#: command its own lateness, not a whole period more. So the lead need not cover the slow
#: tail (where it would make every frame as old as the slowest): a frame ready early waits for
#: its tick, one ready late is used the moment it is, and either way it is about as young as
#: it can be. Side by side at half this machine's CPU with a dashboard page (four rounds),
#: the median against the 80th percentile: frame to command 9.3-11.3 / 16.8-19.6 ms (p50 /
#: p99) against 10.2-12.9 / 15.5-17.6 ms.
PERCENTILE = 50.0
#: Shortest wait for the frame captured for a tick, as a share of the control period (8 ms at
#: 50 Hz); where the lead leaves more room before the next capture, the wait takes it.
FRAME_WAIT_SHARE = 0.4
#: Margin above it [s]: the result's trip through the pipe, a wake-up a little early.
MARGIN_S = 0.001
#: The percentile of the ticks' poll offsets (from the deadline to the look for frames) the
#: lead counts on: the tick that polls soonest must still find the frame.
POLL_PERCENTILE = 1.0
#: Shortest lead [s]: below it the capture and the tick would compete for the loop's core.
MIN_LEAD_S = 0.003
#: The lead leaves this much of the control period to the tick before the capture [s].
TICK_RESERVE_S = 0.002


def frame_wait_s(period_s: float, lead_s: float) -> float:
    """Longest a tick waits, from its deadline, for the frame captured for it [s]: until the
    tick's reserve before the next capture (which is ``lead_s`` before the next tick), and at
    least :data:`FRAME_WAIT_SHARE` of the period. A frame slower than that is left to the next
    tick."""
    return max(FRAME_WAIT_SHARE * period_s, period_s - lead_s - TICK_RESERVE_S)


class CaptureLead:
    """The capture lead of a live trial's driven camera.

    Args:
        initial_s: The lead before enough frames are measured (and in simulated time) [s].
        period_s: The control period [s]: the lead stays below it.
    """

    def __init__(self, initial_s: float, period_s: float):
        self.max_s = max(MIN_LEAD_S, period_s - TICK_RESERVE_S)
        self.initial_s = min(max(initial_s, MIN_LEAD_S), self.max_s)
        self._latencies_s: deque[float] = deque(maxlen=WINDOW_FRAMES)
        self._poll_offsets_s: deque[float] = deque(maxlen=WINDOW_FRAMES)
        self._lead_s = self.initial_s
        self._stale = False  # frames observed since the lead was last worked out

    def observe(self, capture_ns: int, ready_ns: int | None) -> None:
        """A frame captured at ``capture_ns`` was ready at ``ready_ns`` (None: simulated time).

        Only kept here: the lead is worked out when it is next asked for (:attr:`lead_s`, by
        the next capture's schedule, after the tick's command), not between the frame's
        arrival and the command that uses it, where its percentiles would add to every
        frame's latency."""
        if ready_ns is None:
            return
        self._latencies_s.append(max(0.0, (ready_ns - capture_ns) * 1e-9))
        self._stale = True

    def polled(self, offset_ns: int) -> None:
        """A tick looked for its frames ``offset_ns`` after its deadline."""
        self._poll_offsets_s.append(offset_ns * 1e-9)

    @property
    def lead_s(self) -> float:
        """The lead now [s]."""
        if self._stale and len(self._latencies_s) >= MIN_FRAMES:
            poll_s = float(np.percentile(self._poll_offsets_s, POLL_PERCENTILE)) if self._poll_offsets_s else 0.0
            wanted = float(np.percentile(self._latencies_s, PERCENTILE)) + MARGIN_S - max(0.0, poll_s)
            self._lead_s = min(max(wanted, MIN_LEAD_S), self.max_s)
        self._stale = False
        return self._lead_s

    @property
    def lead_ns(self) -> int:
        """The lead now [ns]."""
        return int(round(self.lead_s * 1e9))

    @property
    def saturated(self) -> bool:
        """Whether the frames take longer than the longest lead: vision cannot keep up with the tick."""
        return len(self._latencies_s) >= MIN_FRAMES and float(np.percentile(self._latencies_s, 50)) > self.max_s
