"""Ctrl-C and SIGTERM during a trial: they ask for the safe stop, and never interrupt it.

The handlers raise nothing: a signal sets a flag that the control loop reads every tick,
so no exception can land in the middle of a command, a log write or the stop itself. Once
the stop has begun, further signals are acknowledged on stderr and change nothing, except
that three SIGINTs within :data:`SKIP_WINDOW_S` skip the wait for the final posture: the
command that stops the walk has been sent by then, and is never skipped.

Handlers can only be installed from the main thread; elsewhere (a worker) the guard does
nothing and the defaults stay.
"""

from __future__ import annotations

import collections
import signal
import sys
import threading
import time
from types import FrameType

#: Three SIGINTs within this long skip the final posture wait of a stop [s].
SKIP_WINDOW_S = 2.0
#: SIGINTs within the window that skip the wait.
SKIP_COUNT = 3

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """SIGINT and SIGTERM handlers for one trial; a context manager.

    Attributes:
        requested: Set by the first signal: the trial should stop.
        skip_wait: Set by three SIGINTs within the window during the stop.
    """

    def __init__(self, stream=None):
        self.requested = threading.Event()
        self.skip_wait = threading.Event()
        self._stream = stream
        self._stopping = False
        self._sigints: collections.deque[float] = collections.deque()
        self._previous: dict[int, object] = {}
        self._depth = 0
        self.received: list[str] = []

    def __enter__(self) -> StopSignals:
        self.install()
        return self

    def __exit__(self, *exc: object) -> None:
        self.uninstall()

    def install(self) -> None:
        """Install the handlers (from the main thread only). Calls nest: the handlers stay
        until the outermost :meth:`uninstall` (a command guards its whole run, the runner
        its trial)."""
        self._depth += 1
        if self._previous or threading.current_thread() is not threading.main_thread():
            return
        for number in _SIGNALS:
            self._previous[number] = signal.signal(number, self._handle)

    def uninstall(self) -> None:
        """Restore the previous handlers, at the outermost call."""
        self._depth = max(self._depth - 1, 0)
        if self._depth:
            return
        for number, previous in self._previous.items():
            signal.signal(number, previous)
        self._previous.clear()

    def stopping(self) -> None:
        """The stop has begun: from now on signals are acknowledged, never acted on."""
        self._stopping = True

    def _say(self, text: str) -> None:
        stream = self._stream if self._stream is not None else sys.stderr
        try:
            stream.write(f"\nnao-lab: {text}\n")
            stream.flush()
        except (OSError, ValueError):
            pass  # a closed terminal must not break the stop

    def _handle(self, number: int, frame: FrameType | None) -> None:
        name = signal.Signals(number).name
        self.received.append(name)
        now = time.monotonic()
        if number == signal.SIGINT:
            self._sigints.append(now)
            while self._sigints and now - self._sigints[0] > SKIP_WINDOW_S:
                self._sigints.popleft()
        if not self.requested.is_set():
            self.requested.set()
            self._say(f"{name}: stopping the trial safely (the robot is brought to a stand; the log is kept)")
            return
        if self._stopping and len(self._sigints) >= SKIP_COUNT and number == signal.SIGINT:
            if not self.skip_wait.is_set():
                self.skip_wait.set()
                self._say("skipping the wait for the final posture: the stop was commanded, its end is not confirmed")
            return
        self._say(
            f"{name}: the safe stop is under way and will not be interrupted; "
            f"press Ctrl-C {SKIP_COUNT} times within {SKIP_WINDOW_S:.0f} s to skip only the wait for the final posture"
        )
