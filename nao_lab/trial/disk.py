"""Room for the trial's log: checked before the trial, watched during it.

A log that fills the disk loses its end and, worse, the writer's failure used to reach the
control loop. So the trial refuses to start without room for its planned length, and stops
safely (reason ``disk_low``) while there is still room for the stop's own messages and for
closing the file.

The rate a log grows at is measured: at the start, from the trials already recorded in the
same directory (each summary beside its log gives the duration); during the trial, from the
log itself.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from nao_lab.errors import ConfigError
from nao_lab.trial.safety import Abort

#: A log's growth [bytes per trial second] when no earlier trial in the directory tells:
#: the default 30 s trial (camera frames logged at 5 Hz) wrote 1.7 MB/s; rounded up.
DEFAULT_LOG_BYTES_PER_S = 2.0e6
#: Room always kept: the stop's messages, the file's summary and index, a recovery [bytes].
RESERVE_BYTES = 8 * 1024 * 1024
#: How often the free space is looked at during a trial [s of the run's clock].
WATCH_PERIOD_S = 0.25
#: The newest earlier trials whose rate counts.
_RECENT_TRIALS = 5
_MIB = 1024 * 1024


def measured_log_rate(directory: Path) -> tuple[float, str]:
    """The log growth rate [bytes/s] of the newest trials in ``directory``, and where it is from."""
    rates = []
    for summary in sorted(directory.glob("*.json"), key=lambda p: p.stat().st_mtime, reverse=True)[:_RECENT_TRIALS]:
        log = summary.with_suffix(".mcap")
        try:
            duration_s = float(json.loads(summary.read_text()).get("duration_s") or 0.0)
            size = log.stat().st_size
        except (OSError, ValueError, TypeError, AttributeError):
            continue
        if duration_s >= 1.0:
            rates.append(size / duration_s)
    if not rates:
        return DEFAULT_LOG_BYTES_PER_S, "the default trial's rate"
    return max(max(rates), 0.25 * DEFAULT_LOG_BYTES_PER_S), f"measured on the last {len(rates)} trial(s) here"


def free_bytes(directory: Path) -> int:
    """Free bytes on the file system that holds ``directory``."""
    return shutil.disk_usage(directory).free


def check_room(directory: Path, planned_s: float, reserve_s: float) -> float:
    """Refuse a trial whose log would not fit; returns the rate it was judged at [bytes/s].

    Raises:
        ConfigError: Less room than ``planned_s`` (plus ``reserve_s`` and the fixed reserve)
            of log at the measured rate (exit 2: nothing has moved).
    """
    rate, source = measured_log_rate(directory)
    need = rate * (planned_s + reserve_s) + RESERVE_BYTES
    free = free_bytes(directory)
    if free < need:
        raise ConfigError(
            f"the disk holding {directory} has {free / _MIB:.1f} MiB free, and a {planned_s:.0f} s trial needs about "
            f"{need / _MIB:.0f} MiB ({rate / 1e6:.1f} MB/s, {source}, and a reserve): free some space or give another --output",
            field="--output",
        )
    return rate


class DiskWatch:
    """Watches the free space while a trial logs; an Abort("disk_low") before the disk fills.

    Args:
        log_path: The log being written.
        rate_bytes_s: The rate the start was judged at [bytes/s]: the floor of the estimate
            until the log itself has grown for a while.
        reserve_s: Seconds of log that must always fit, beyond the fixed reserve.
        start_ns: The run's clock at the start [ns].
    """

    def __init__(self, log_path: Path, rate_bytes_s: float, reserve_s: float, start_ns: int):
        self.log_path = Path(log_path)
        self.rate_bytes_s = float(rate_bytes_s)
        self.reserve_s = float(reserve_s)
        self._start_ns = int(start_ns)
        self._start_size = self._size()
        self._next_ns = int(start_ns)

    def _size(self) -> int:
        try:
            return os.stat(self.log_path).st_size
        except OSError:
            return 0

    def check(self, now_ns: int) -> Abort | None:
        """Every :data:`WATCH_PERIOD_S`: an Abort when less than the reserve is left."""
        if now_ns < self._next_ns:
            return None
        self._next_ns = now_ns + int(WATCH_PERIOD_S * 1e9)
        elapsed_s = (now_ns - self._start_ns) * 1e-9
        if elapsed_s >= 2.0:
            self.rate_bytes_s = max(self.rate_bytes_s, (self._size() - self._start_size) / elapsed_s)
        try:
            free = free_bytes(self.log_path.parent)
        except OSError as error:
            return Abort("disk_low", f"cannot tell the free space for the log: {error}", now_ns)
        need = self.rate_bytes_s * self.reserve_s + RESERVE_BYTES
        if free >= need:
            return None
        return Abort(
            "disk_low",
            f"the disk holding the log has {free / _MIB:.1f} MiB free, less than {need / _MIB:.1f} MiB "
            f"({self.reserve_s:.0f} s of log at {self.rate_bytes_s / 1e6:.1f} MB/s and a reserve): "
            "stopping before it fills",
            now_ns,
        )
