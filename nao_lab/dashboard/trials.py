"""The library of recorded trials in a directory, as the dashboard's API serves them: which
trials there are, their cached logs, and the answers. What one log looks like on its page (its
series, overlays, path in pixels) is :mod:`.trial_view`.

Each trial is one MCAP log, ``<UTC>_<name>.mcap``, and its summary ``<UTC>_<name>.json``
beside it (``<log>.mcap.json`` is accepted too): the metrics dict of
``nao-lab run-trial --json`` (``rms_x_error_m``, ``final_x_error_m``, ``steps``,
``abort_reason``, ...). A log without a summary (a crashed trial, an older log) is still
listed, from its metadata, and says "no summary".

Listing reads only the metadata at the head of each log (the recorder writes it first), so a
directory of 100 MB logs lists quickly. A trial's plots are its log's read model
(:func:`nao_lab.log.trial_log.read_trial_log`: one pass, the series, footholds and events
every reader of a log shares); it is cached (a small LRU, keyed by the file's size and
modification time, so a log still being written is read again when it grew). Camera frames
are read on demand, by their stamp, with the log's chunk index; they are never all held in
memory.

Answers (plain JSON-able dicts; non-finite numbers are None):

* :meth:`TrialLibrary.rows`: one row per log, newest first: ``name`` (the log's file name
  without ``.mcap``), ``file``, ``date`` (UTC, ISO 8601), ``config``, ``robot`` (backend),
  ``robot_kind`` (mock, simulation, emulator, real), ``body_id``, ``mode`` ("closed loop" or
  "open loop"), ``open_loop``, ``duration_s``, ``rms_x_error_m``, ``final_x_error_m``,
  ``steps``, ``abort_reason``, ``summary`` ("ok", "no summary" or "unreadable summary: ..."),
  ``size_bytes``, ``log_format`` (the log's format version; None when its head cannot be
  read), ``error`` (why the log cannot be read, or None).
* :meth:`TrialLibrary.detail`: the row, plus ``metrics`` (the summary dict, or None),
  ``start_ns`` (t = 0 of every ``t_s``), ``truncated``, ``series`` (columns ``t_s``,
  ``x_b_m``, ``x_d_m``, ``error_m`` = x_b - x_d, ``y_b_m``, ``y_d_m``, ``x_estimate_m``,
  ``y_estimate_m``; ``source``: whether x_b is the simulator's ground truth or the estimate
  p_b; ``stride``: 1, or the decimation of a long trial), ``footholds`` ({step, side, x_m,
  y_m, planned_y_m, t_s}), ``events`` ({t_s, level, name, message}), ``frames`` (how many).
* :meth:`TrialLibrary.frames`, :meth:`TrialLibrary.frame_jpeg`,
  :meth:`TrialLibrary.frame_detections`: the camera frames ({index, stamp_ns, t_s}), one
  frame's JPEG, and the detections nearest to it.
"""

from __future__ import annotations

import json
import math
import re
import threading
from collections import OrderedDict
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.dashboard.security import TRIAL_NAME_PATTERN, TrialNotFound, trial_file
from nao_lab.dashboard.trial_view import ParsedLog, base_px, nearest_index, overlay_of, parse_log, path_px
from nao_lab.errors import LogReadError
from nao_lab.log.trial_log import Frame, format_version_of, read_head_metadata
from nao_lab.status import robot_kind

#: Points of a trial's series answered by default; longer trials are decimated.
DEFAULT_MAX_POINTS = 20_000
#: Parsed logs kept.
DEFAULT_CACHE_SIZE = 4
#: Camera frames kept (their JPEG bytes), across logs.
FRAME_CACHE_SIZE = 64

_NAME_STAMP = re.compile(r"(\d{8}T\d{6}Z)_")


class TrialUnreadable(Exception):
    """A trial's log exists but cannot be read (not MCAP, damaged).

    Attributes:
        name: The trial.
        reason: What is wrong with it.
    """

    def __init__(self, name: str, reason: str):
        self.name = name
        self.reason = reason
        super().__init__(f"trial '{name}' cannot be read: {reason}")


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _column(values: np.ndarray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def _file_key(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_mtime_ns, stat.st_size


def _run_settings(metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    try:
        resolved = json.loads(metadata.get("config", {}).get("resolved_json", "{}"))
        run = resolved.get("_run", {}) if isinstance(resolved, dict) else {}
        return run if isinstance(run, dict) else {}
    except ValueError:
        return {}


def _date(stem: str, metadata: dict[str, dict[str, str]], mtime_ns: int) -> str:
    """The trial's UTC start: from its file name, else the recorder's metadata, else the file."""
    match = _NAME_STAMP.match(stem)
    if match:
        try:
            return datetime.strptime(match.group(1), "%Y%m%dT%H%M%SZ").replace(tzinfo=timezone.utc).isoformat().replace("+00:00", "Z")
        except ValueError:
            pass
    created = metadata.get("nao_lab.recorder", {}).get("created_utc_ns", "")
    stamp_ns = int(created) if created.isdigit() else mtime_ns
    return datetime.fromtimestamp(stamp_ns / 1e9, timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


class TrialLibrary:
    """The trials of one directory: list them, plot one, step through its camera frames.

    Thread-safe: the server answers from a thread pool.

    Args:
        trials_dir: The directory of the logs (``nao-lab run-trial --output``).
        cache_size: Parsed logs kept in memory.
    """

    def __init__(self, trials_dir: str | Path, cache_size: int = DEFAULT_CACHE_SIZE):
        self.trials_dir = Path(trials_dir)
        self.cache_size = max(1, int(cache_size))
        self._lock = threading.Lock()
        self._parse_lock = threading.Lock()  # one log parsed at a time: memory stays bounded
        self._parsed: OrderedDict[Path, tuple[tuple[int, int], ParsedLog]] = OrderedDict()
        self._rows: dict[Path, tuple[tuple, dict[str, Any]]] = {}
        self._frames: OrderedDict[tuple, bytes] = OrderedDict()

    # ------------------------------------------------------------------ listing
    def rows(self) -> list[dict[str, Any]]:
        """One row per log of the directory, newest first (see the module's docstring)."""
        try:
            entries = list(self.trials_dir.iterdir())
        except OSError:  # missing or unreadable: nothing to list
            return []
        rows = []
        seen = set()
        for entry in entries:
            if entry.suffix != ".mcap" or not TRIAL_NAME_PATTERN.fullmatch(entry.name):
                continue
            try:
                path = trial_file(self.trials_dir, entry.name)
            except TrialNotFound:
                continue  # a directory, or a link out of the trials directory
            rows.append(self._row(entry.stem, path))
            seen.add(path)
        with self._lock:
            for stale in set(self._rows) - seen:
                del self._rows[stale]
        rows.sort(key=lambda row: (row["date"], row["name"]), reverse=True)
        return rows

    def _summary_path(self, stem: str) -> Path | None:
        for suffix in (".json", ".mcap.json"):
            try:
                return trial_file(self.trials_dir, stem, suffix)
            except TrialNotFound:
                continue
        return None

    def _row(self, stem: str, path: Path) -> dict[str, Any]:
        summary_path = self._summary_path(stem)
        try:
            key = (_file_key(path), None if summary_path is None else _file_key(summary_path))
        except OSError:
            key = None
        with self._lock:
            cached = self._rows.get(path)
        if cached is not None and key is not None and cached[0] == key:
            return cached[1]
        row = self._build_row(stem, path, summary_path)
        if key is not None:
            with self._lock:
                self._rows[path] = (key, row)
        return row

    def _build_row(self, stem: str, path: Path, summary_path: Path | None) -> dict[str, Any]:
        error = None
        try:
            metadata = read_head_metadata(path)
        except (LogReadError, OSError) as failure:
            metadata, error = {}, str(failure)
        metrics, summary = _read_summary(summary_path)
        metrics = metrics or {}
        run = _run_settings(metadata)
        robot_meta = metadata.get("robot", {})
        backend = robot_meta.get("backend") or run.get("robot") or metrics.get("robot")
        backend = backend if isinstance(backend, str) else None
        open_loop = run.get("open_loop", metrics.get("open_loop"))
        if open_loop is None and "open_loop" in metadata.get("gains", {}):
            open_loop = metadata["gains"]["open_loop"] == "True"
        open_loop = open_loop if isinstance(open_loop, bool) else None
        try:
            stat = path.stat()
            size, mtime_ns = stat.st_size, stat.st_mtime_ns
        except OSError:
            size, mtime_ns = None, 0
        return _finite(
            {
                "name": stem,
                "file": f"{stem}.mcap",
                "date": _date(stem, metadata, mtime_ns),
                "config": metadata.get("config", {}).get("name"),
                "robot": backend,
                "robot_kind": robot_kind(backend, robot_meta.get("emulated") == "true") if backend else None,
                "body_id": robot_meta.get("body_id"),
                "mode": None if open_loop is None else ("open loop" if open_loop else "closed loop"),
                "open_loop": open_loop,
                "duration_s": metrics.get("duration_s", run.get("duration_s")),
                "rms_x_error_m": metrics.get("rms_x_error_m"),
                "final_x_error_m": metrics.get("final_x_error_m"),
                "steps": metrics.get("steps"),
                "abort_reason": metrics.get("abort_reason"),
                "summary": summary,
                "size_bytes": size,
                "log_format": format_version_of(metadata) if error is None else None,
                "error": error,
            }
        )

    # ------------------------------------------------------------------ one trial
    def row(self, name: str) -> dict[str, Any]:
        """The listing row of trial ``name``.

        Raises:
            TrialNotFound: No such log in the directory (or not a plain name).
        """
        path = trial_file(self.trials_dir, name)
        return self._row(name.removesuffix(".mcap"), path)

    def detail(self, name: str, max_points: int = DEFAULT_MAX_POINTS) -> dict[str, Any]:
        """Trial ``name``'s row, metrics, series, footholds and events (see the module's docstring).

        Args:
            name: The trial.
            max_points: Longest series answered; a longer one is decimated by a stride.

        Raises:
            TrialNotFound: No such log in the directory (or not a plain name).
            TrialUnreadable: The log cannot be read.
        """
        row = self.row(name)
        path = trial_file(self.trials_dir, name)
        parsed = self._parse(name, path)
        metrics, _ = _read_summary(self._summary_path(name.removesuffix(".mcap")))
        n = len(parsed.series.get("t_s", ()))
        stride = max(1, math.ceil(n / max(1, int(max_points))))
        series: dict[str, Any] = {key: _column(values[::stride]) for key, values in parsed.series.items()}
        for key in ("t_s", "x_b_m", "x_d_m", "error_m", "y_b_m", "y_d_m", "x_estimate_m", "y_estimate_m"):
            series.setdefault(key, [])
        series.update(source=parsed.source, stride=stride, points=n)
        return dict(
            row,
            metrics=None if metrics is None else _finite(metrics),
            start_ns=parsed.start_ns,
            truncated=parsed.truncated,
            series=series,
            footholds=_finite(parsed.footholds),
            events=_finite(parsed.events),
            frames=len(parsed.frames),
            path_px=path_px(parsed),
        )

    def frames(self, name: str) -> list[dict[str, Any]]:
        """The camera frames of trial ``name``: [{index, stamp_ns, t_s}], in log order.

        Raises:
            TrialNotFound: No such log. TrialUnreadable: The log cannot be read.
        """
        parsed = self._parse(name, trial_file(self.trials_dir, name))
        start = parsed.start_ns
        return [{"index": i, "stamp_ns": f.stamp_ns, "t_s": None if start is None else (f.stamp_ns - start) / 1e9} for i, f in enumerate(parsed.frames)]

    def frame_jpeg(self, name: str, index: int) -> bytes:
        """The JPEG bytes of camera frame ``index`` of trial ``name``.

        Raises:
            TrialNotFound: No such log, or no such frame. TrialUnreadable: The log cannot be read.
        """
        path = trial_file(self.trials_dir, name)
        parsed = self._parse(name, path)
        frame = self._frame(name, parsed, index)
        key = (path, _file_key(path), index)
        with self._lock:
            if key in self._frames:
                self._frames.move_to_end(key)
                return self._frames[key]
        try:
            jpeg = parsed.log.frame_jpeg(frame)
        except (LogReadError, OSError) as error:
            raise TrialUnreadable(name, str(error)) from None
        except Exception as error:
            raise TrialUnreadable(name, f"{type(error).__name__}: {error}") from None
        if jpeg is None:
            raise TrialNotFound(name, f"no camera frame at {frame.stamp_ns} ns (was the log rewritten?)")
        with self._lock:
            self._frames[key] = jpeg
            while len(self._frames) > FRAME_CACHE_SIZE:
                self._frames.popitem(last=False)
        return jpeg

    def frame_detections(self, name: str, index: int) -> dict[str, Any]:
        """The detections logged nearest to camera frame ``index`` of trial ``name``:
        {index, stamp_ns, offset_ms (detections minus frame), detections (the live layout,
        see :func:`.trial_view.overlay_of`, or None when the log has none), raw (the logged message)}.

        Raises:
            TrialNotFound: No such log, or no such frame. TrialUnreadable: The log cannot be read.
        """
        path = trial_file(self.trials_dir, name)
        parsed = self._parse(name, path)
        stamp = self._frame(name, parsed, index).stamp_ns
        answer: dict[str, Any] = {"index": index, "stamp_ns": stamp, "offset_ms": None, "detections": None, "raw": None}
        stamps = parsed.detection_stamps_ns
        if not len(stamps):
            return answer
        detection = parsed.detections[int(nearest_index(stamps, np.array([stamp], dtype=np.int64))[0])]
        nearest, raw = detection.stamp_ns, detection.message
        try:
            overlay = overlay_of(raw)
            overlay["base_px"] = base_px(parsed, stamp)
        except (KeyError, TypeError, ValueError):
            overlay = None
        answer.update(offset_ms=(nearest - stamp) / 1e6, detections=overlay, raw=_finite(raw))
        return answer

    @staticmethod
    def _frame(name: str, parsed: ParsedLog, index: int) -> Frame:
        if not isinstance(index, int) or not 0 <= index < len(parsed.frames):
            raise TrialNotFound(name, f"no camera frame {index} (the log has {len(parsed.frames)})")
        return parsed.frames[index]

    def _parse(self, name: str, path: Path) -> ParsedLog:
        try:
            key = _file_key(path)
        except OSError as error:
            raise TrialNotFound(name, str(error)) from None
        with self._lock:
            cached = self._parsed.get(path)
            if cached is not None and cached[0] == key:
                self._parsed.move_to_end(path)
                return cached[1]
        with self._parse_lock:
            with self._lock:  # parsed by another request while this one waited
                cached = self._parsed.get(path)
                if cached is not None and cached[0] == key:
                    return cached[1]
            try:
                parsed = parse_log(path)
            except (LogReadError, OSError) as error:
                raise TrialUnreadable(name, str(error)) from None
            except Exception as error:
                raise TrialUnreadable(name, f"{type(error).__name__}: {error}") from None
        with self._lock:
            self._parsed[path] = (key, parsed)
            self._parsed.move_to_end(path)
            while len(self._parsed) > self.cache_size:
                self._parsed.popitem(last=False)
        return parsed


def _read_summary(path: Path | None) -> tuple[dict[str, Any] | None, str]:
    """The summary dict beside a log, and "ok", "no summary" or why it cannot be read."""
    if path is None:
        return None, "no summary"
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        return None, f"unreadable summary: {error}"
    if not isinstance(metrics, dict):
        return None, "unreadable summary: not a JSON object"
    return metrics, "ok"
