"""The running trial as the dashboard server knows it: its messages folded into one state.

The server process folds every message of :mod:`nao_lab.status` as it arrives
(:meth:`LiveState.fold`, :meth:`LiveState.set_image`) and answers two questions from it:

* :meth:`LiveState.snapshot`: everything a page needs when it opens, late included: the last
  trial, checklist, state and detections messages, the trial's tick history, its footholds,
  the newest camera frame's index; after the trial ended, its final state.
* :meth:`LiveState.delta`: what changed since a cursor, for the WebSocket pushes.

Both take ``max_points``: a snapshot's ticks are then decimated to at most that many rows
(:func:`decimated_indices`), the newest half at full rate, so a page opened late into a long
trial gets what it can plot, not megabytes it would thin itself.

Every change bumps a cursor (an integer); a page keeps the cursor of the last snapshot or
delta it applied and gets only what is newer. A ``trial`` message starts a new trial: the
history is cleared (the newest camera frame stays) and a cursor from before it is answered
with a full snapshot, so a page never mixes two trials.

History is kept compactly, as columns of floats: a 30 min trial at 50 Hz is 90 000 ticks
(about 4 MB). Past ``max_ticks`` the older half is thinned to every other tick, so a longer
trial keeps all of its recent ticks and ever coarser older ones, in bounded memory.

Snapshot and delta layout (keys of a delta are present only when they changed)::

    type        "snapshot" or "delta"
    cursor      this answer's cursor (send it back as ``since``)
    generation  counts trials: it changes when a new trial starts
    trial, checklist, state, detections   the last message of that type, as sent (or null)
    tick        the last tick message, complete (or null)
    ticks       the ticks in time order, each {t_s, x_b_m, x_d_m, y_b_m, y_d_m, error_m};
                the last one is the complete tick message
    footholds   the foothold messages, in order (a delta: the new ones)
    frame       the newest camera frame {index, stamp_ns, bytes} (or null): GET /api/camera.jpg
    received    {messages, images, ignored, rejected}: what the server got from the trial
"""

from __future__ import annotations

import math
import threading
from array import array
from bisect import bisect_right
from collections.abc import Mapping
from typing import Any

from nao_lab import status as messages

#: Tick fields kept as history, the columns of the plots.
SERIES_FIELDS = ("t_s", "x_b_m", "x_d_m", "y_b_m", "y_d_m", "error_m")
#: Message types whose last message is kept as it is.
LAST_MESSAGE_TYPES = ("trial", "checklist", "state", "detections")
#: The state before any trial.
IDLE_STATE: dict[str, Any] = messages.state("idle")
#: Ticks kept at full rate: 30 min at 50 Hz.
DEFAULT_MAX_TICKS = 90_000
#: Footholds kept: a very long trial's steps.
DEFAULT_MAX_FOOTHOLDS = 20_000


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


class LiveState:
    """The current state and history of the trial the dashboard serves; thread-safe.

    Args:
        max_ticks: Ticks kept before the older half is thinned.
        max_footholds: Footholds kept (the oldest are dropped past it).
    """

    def __init__(self, max_ticks: int = DEFAULT_MAX_TICKS, max_footholds: int = DEFAULT_MAX_FOOTHOLDS):
        if max_ticks < 4 or max_footholds < 1:
            raise ValueError(f"max_ticks must be >= 4 and max_footholds >= 1, got {max_ticks}, {max_footholds}")
        self.max_ticks = int(max_ticks)
        self.max_footholds = int(max_footholds)
        self._lock = threading.Lock()
        self._cursor = 0
        self._generation = 0
        self._reset_cursor = 0  # a cursor below it predates the current trial
        self._counts = {"messages": 0, "images": 0, "ignored": 0, "rejected": 0}
        self._image: tuple[bytes, int, int] | None = None  # jpeg, stamp_ns, frame index
        self._image_cursor = 0
        self._clear_trial()

    def _clear_trial(self) -> None:
        self._last: dict[str, dict[str, Any] | None] = {name: None for name in LAST_MESSAGE_TYPES}
        self._last["state"] = dict(IDLE_STATE)
        self._changed = {name: 0 for name in (*LAST_MESSAGE_TYPES, "tick")}
        self._tick: dict[str, Any] | None = None
        self._series = {name: array("d") for name in SERIES_FIELDS}
        self._tick_cursors = array("q")
        self._footholds: list[dict[str, Any]] = []
        self._foothold_cursors: list[int] = []

    # ------------------------------------------------------------------ folding
    @property
    def cursor(self) -> int:
        """The cursor of the latest change."""
        with self._lock:
            return self._cursor

    def fold(self, message: Mapping[str, Any]) -> None:
        """Take one message of :mod:`nao_lab.status` into the state.

        A message of an unknown type is counted as ignored, a malformed one as rejected;
        neither raises: a trial's bug must not take the dashboard down.
        """
        kind = message.get("type") if isinstance(message, Mapping) else None
        with self._lock:
            if kind not in (*LAST_MESSAGE_TYPES, "tick", "foothold"):
                self._counts["ignored"] += 1
                return
            try:
                if kind == "tick":
                    self._fold_tick(message)
                elif kind == "foothold":
                    self._fold_foothold(message)
                else:
                    self._fold_last(kind, message)
            except (KeyError, TypeError, ValueError, OverflowError):
                self._counts["rejected"] += 1
                return
            self._counts["messages"] += 1

    def _fold_last(self, kind: str, message: Mapping[str, Any]) -> None:
        if kind == "state" and not isinstance(message.get("state"), str):
            raise ValueError("a state message without a state")
        if kind == "trial":
            # a new trial: the page must start over (the camera's newest frame stays)
            self._clear_trial()
            self._generation += 1
            self._reset_cursor = self._cursor + 1
        self._cursor += 1
        self._last[kind] = dict(message)
        self._changed[kind] = self._cursor

    def _fold_tick(self, message: Mapping[str, Any]) -> None:
        values = [float(message[name]) for name in SERIES_FIELDS]  # all or nothing: columns stay aligned
        self._cursor += 1
        for name, value in zip(SERIES_FIELDS, values, strict=True):
            self._series[name].append(value)
        self._tick_cursors.append(self._cursor)
        self._tick = dict(message)
        self._changed["tick"] = self._cursor
        if len(self._tick_cursors) > self.max_ticks:
            self._thin_old_ticks()

    def _thin_old_ticks(self) -> None:
        """Every other tick of the older half goes: recent ticks stay at full rate."""
        half = len(self._tick_cursors) // 2
        for name in SERIES_FIELDS:
            column = self._series[name]
            self._series[name] = column[0:half:2] + column[half:]
        self._tick_cursors = self._tick_cursors[0:half:2] + self._tick_cursors[half:]

    def _fold_foothold(self, message: Mapping[str, Any]) -> None:
        for name in ("x_m", "y_m"):
            float(message[name])
        self._cursor += 1
        self._footholds.append(dict(message))
        self._foothold_cursors.append(self._cursor)
        if len(self._footholds) > self.max_footholds:
            del self._footholds[0], self._foothold_cursors[0]

    def set_image(self, stamp_ns: int, jpeg: bytes) -> None:
        """Keep ``jpeg`` as the newest camera frame (captured at ``stamp_ns``)."""
        with self._lock:
            index = 0 if self._image is None else self._image[2] + 1
            self._cursor += 1
            self._image = (bytes(jpeg), int(stamp_ns), index)
            self._image_cursor = self._cursor
            self._counts["images"] += 1

    def latest_image(self) -> tuple[bytes, int, int] | None:
        """(JPEG bytes, stamp [ns], frame index) of the newest camera frame, or None."""
        with self._lock:
            return self._image

    # ------------------------------------------------------------------ answers
    @property
    def state(self) -> dict[str, Any]:
        """The last state message (idle before any)."""
        with self._lock:
            return dict(self._last["state"] or IDLE_STATE)

    @property
    def last_tick(self) -> dict[str, Any] | None:
        """The last tick message, or None."""
        with self._lock:
            return self._tick

    def snapshot(self, max_points: int | None = None) -> dict[str, Any]:
        """Everything a page that opens now needs (see the module's docstring).

        Args:
            max_points: At most this many ticks (>= 2): the newest half at full rate, the
                older ticks evenly thinned; None: all that are kept.
        """
        with self._lock:
            old, stride = decimated_indices(len(self._tick_cursors), max_points)
            # copied under the lock (a fold may thin the columns meanwhile), converted after it
            columns = {name: column[0:old:stride] + column[old:] for name, column in self._series.items()}
            answer = self._common("snapshot")
            answer["footholds"] = list(self._footholds)
            tick = self._tick
        answer["ticks"] = _ticks(columns, tick)
        return answer

    def delta(self, since: int, max_points: int | None = None) -> dict[str, Any]:
        """What changed after cursor ``since``; a full snapshot when ``since`` predates the
        current trial (or is not a cursor of this state), of at most ``max_points`` ticks."""
        with self._lock:
            if not isinstance(since, int) or since < self._reset_cursor or since > self._cursor:
                stale = True
            else:
                stale = False
                answer: dict[str, Any] = {"type": "delta", "cursor": self._cursor, "since": since, "generation": self._generation}
                for kind in LAST_MESSAGE_TYPES:
                    if self._changed[kind] > since:
                        answer[kind] = self._last[kind]
                if self._changed["tick"] > since:
                    first = bisect_right(self._tick_cursors, since)
                    columns = {name: column[first:] for name, column in self._series.items()}
                    answer["tick"] = self._tick
                    answer["ticks"] = _ticks(columns, self._tick)
                first = bisect_right(self._foothold_cursors, since)
                if first < len(self._footholds):
                    answer["footholds"] = self._footholds[first:]
                if self._image_cursor > since and self._image is not None:
                    answer["frame"] = _frame(self._image)
        return self.snapshot(max_points) if stale else answer

    def _common(self, kind: str) -> dict[str, Any]:
        answer: dict[str, Any] = {"type": kind, "cursor": self._cursor, "generation": self._generation}
        answer.update(self._last)
        answer["state"] = self._last["state"] or dict(IDLE_STATE)
        answer["tick"] = self._tick
        answer["frame"] = None if self._image is None else _frame(self._image)
        answer["received"] = dict(self._counts)
        return answer


def decimated_indices(count: int, max_points: int | None) -> tuple[int, int]:
    """Which of ``count`` rows a snapshot of at most ``max_points`` rows sends: (old, stride).

    The rows ``[0:old:stride]`` (the older ones, evenly thinned, the first kept: the plots
    still start at the trial's start) and then all of ``[old:]`` (the newest half of
    ``max_points``, at full rate). ``max_points`` None, or not fewer rows than it: all rows.
    """
    if max_points is None or count <= max_points:
        return 0, 1
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points}")
    recent = max_points // 2
    old = count - recent
    stride = -(-old // (max_points - recent))  # ceil: the older rows fit in what is left
    return old, stride


def _frame(image: tuple[bytes, int, int]) -> dict[str, Any]:
    jpeg, stamp_ns, index = image
    return {"index": index, "stamp_ns": stamp_ns, "bytes": len(jpeg)}


def _ticks(columns: Mapping[str, array], last_tick: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """Rows of the tick columns (non-finite values as None); the last row is the complete tick."""
    lists = [[_finite_or_none(v) for v in columns[name]] for name in SERIES_FIELDS]
    rows = [dict(zip(SERIES_FIELDS, values, strict=True)) for values in zip(*lists, strict=True)]
    if rows and last_tick is not None:
        rows[-1] = dict(last_tick)
    return rows
