"""What recording costs a control loop (for `nao-lab bench` and tools/bench_recorder.py)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from nao_lab.errors import RecorderError
from nao_lab.log.recorder import Recorder


@dataclass(frozen=True)
class RecorderCostReport:
    """Recorder cost on a loop sleeping to absolute deadlines, recording on and off.

    Both modes run in one process, interleaved segment by segment, so the machine's noise hits
    both alike. Lateness is wake-up time minus deadline; costs are caller-side wall time.

    Attributes:
        rate_hz: Loop rate [Hz].
        ticks_on: Ticks measured with recording on.
        ticks_off: Ticks measured with recording off.
        messages_per_tick: record() calls per tick, the image included.
        image_bytes: Size of the JPEG recorded every tick [bytes] (0: no image).
        record_p50_ms: Median cost of one record() call of a JSON message [ms].
        record_p99_ms: 99th percentile of the same [ms].
        image_record_p50_ms: Median cost of record_image_jpeg() [ms].
        image_record_p99_ms: 99th percentile of the same [ms].
        tick_record_p50_ms: Median cost of all record calls of one tick [ms].
        tick_record_p99_ms: 99th percentile of the same [ms].
        lateness_on_p50_ms: Median wake-up lateness, recording on [ms].
        lateness_on_p99_ms: 99th percentile, recording on [ms].
        lateness_on_max_ms: Worst lateness, recording on [ms].
        lateness_off_p50_ms: Median wake-up lateness, recording off [ms].
        lateness_off_p99_ms: 99th percentile, recording off [ms].
        lateness_off_max_ms: Worst lateness, recording off [ms].
        overruns: Ticks that woke more than a period late (both modes).
        messages_written: Messages in the log.
        messages_dropped: Messages dropped because the writer fell behind.
        bytes_written: Log size [bytes].
        write_rate_mb_s: Log bytes per second of recording-on time [MB/s].
    """

    rate_hz: float
    ticks_on: int
    ticks_off: int
    messages_per_tick: int
    image_bytes: int
    record_p50_ms: float
    record_p99_ms: float
    image_record_p50_ms: float
    image_record_p99_ms: float
    tick_record_p50_ms: float
    tick_record_p99_ms: float
    lateness_on_p50_ms: float
    lateness_on_p99_ms: float
    lateness_on_max_ms: float
    lateness_off_p50_ms: float
    lateness_off_p99_ms: float
    lateness_off_max_ms: float
    overruns: int
    messages_written: int
    messages_dropped: int
    bytes_written: int
    write_rate_mb_s: float


def synthetic_jpeg_1080p(quality: int = 75, seed: int = 0) -> bytes:
    """A 1920x1080 JPEG of smooth random texture, about 200 KB at quality 75 (like a lab frame)."""
    import cv2
    import numpy as np

    coarse = np.random.default_rng(seed).integers(0, 255, (54, 96), dtype=np.uint8)
    image = cv2.cvtColor(cv2.resize(coarse, (1920, 1080), interpolation=cv2.INTER_CUBIC), cv2.COLOR_GRAY2BGR)
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes a valid array
        raise RecorderError("OpenCV could not encode the benchmark image")
    return encoded.tobytes()


def measure_recorder_cost(
    directory: str | Path,
    duration_s: float = 10.0,
    rate_hz: float = 50.0,
    image_jpeg: bytes | None = b"",
    segment_s: float = 1.0,
) -> RecorderCostReport:
    """Measure what recording costs a control loop: record() time and wake-up lateness.

    The loop sleeps to absolute deadlines on a fixed grid (it skips missed ticks rather than
    bursting). Each tick builds one message of every topic (:func:`schemas.example_messages`)
    and, while recording is on, records them and one JPEG frame. Recording alternates on and
    off every ``segment_s``.

    Args:
        directory: Where to write the (deleted afterwards) benchmark log.
        duration_s: Total loop time, both modes together [s].
        rate_hz: Loop rate [Hz].
        image_jpeg: JPEG recorded every tick; ``b""`` (default) uses a synthetic 1080p frame of
            about 200 KB, None records no image.
        segment_s: Length of each on/off segment [s].

    Returns:
        The measured costs.
    """
    import numpy as np

    from nao_lab.log.schemas import example_messages

    if image_jpeg == b"":
        image_jpeg = synthetic_jpeg_1080p()
    path = Path(directory) / f"recorder_bench_{os.getpid()}_{time.time_ns()}.mcap"
    period_ns = int(round(1e9 / rate_hz))
    segment_ticks = max(1, int(round(segment_s * rate_hz)))
    total_ticks = max(2 * segment_ticks, int(round(duration_s * rate_hz)))
    lateness_ns: dict[bool, list[int]] = {True: [], False: []}
    record_ns: list[int] = []
    image_ns: list[int] = []
    tick_ns: list[int] = []
    overruns = 0
    clock = time.monotonic_ns
    timer = time.perf_counter_ns
    try:
        with Recorder(path) as recorder:
            deadline = clock() + period_ns
            for tick in range(total_ticks):
                recording = (tick // segment_ticks) % 2 == 1
                remaining = deadline - clock()
                if remaining > 0:
                    time.sleep(remaining / 1e9)
                woke = clock()
                late = woke - deadline
                lateness_ns[recording].append(late)
                if late > period_ns:
                    overruns += 1
                    deadline += (late // period_ns) * period_ns  # skip missed ticks, never burst
                deadline += period_ns
                stamp_ns = time.time_ns()
                messages = example_messages(stamp_ns)
                if not recording:
                    continue
                tick_start = timer()
                for topic, message in messages.items():
                    start = timer()
                    recorder.record(topic, stamp_ns, message)
                    record_ns.append(timer() - start)
                if image_jpeg is not None:
                    start = timer()
                    recorder.record_image_jpeg(stamp_ns, image_jpeg, "camera")
                    image_ns.append(timer() - start)
                tick_ns.append(timer() - tick_start)
            dropped = recorder.messages_dropped
        stats = recorder.close()
    finally:
        path.unlink(missing_ok=True)

    def pct(values: list[int], q: float) -> float:
        return float(np.percentile(np.asarray(values, dtype=float), q) / 1e6) if values else 0.0

    on_s = len(lateness_ns[True]) / rate_hz
    return RecorderCostReport(
        rate_hz=float(rate_hz),
        ticks_on=len(lateness_ns[True]),
        ticks_off=len(lateness_ns[False]),
        messages_per_tick=len(example_messages(time.time_ns())) + (image_jpeg is not None),
        image_bytes=0 if image_jpeg is None else len(image_jpeg),
        record_p50_ms=pct(record_ns, 50),
        record_p99_ms=pct(record_ns, 99),
        image_record_p50_ms=pct(image_ns, 50),
        image_record_p99_ms=pct(image_ns, 99),
        tick_record_p50_ms=pct(tick_ns, 50),
        tick_record_p99_ms=pct(tick_ns, 99),
        lateness_on_p50_ms=pct(lateness_ns[True], 50),
        lateness_on_p99_ms=pct(lateness_ns[True], 99),
        lateness_on_max_ms=pct(lateness_ns[True], 100),
        lateness_off_p50_ms=pct(lateness_ns[False], 50),
        lateness_off_p99_ms=pct(lateness_ns[False], 99),
        lateness_off_max_ms=pct(lateness_ns[False], 100),
        overruns=overruns,
        messages_written=stats.messages_written,
        messages_dropped=dropped,
        bytes_written=stats.bytes_written,
        write_rate_mb_s=stats.bytes_written / 1e6 / on_s if on_s else 0.0,
    )
