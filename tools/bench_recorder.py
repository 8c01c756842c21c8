"""Benchmark: what the MCAP trial recorder costs a 50 Hz control loop.

Two parts, in one run:

1. Caller-side cost of the transports a recorder could use to hand messages to a writer
   process: a ``multiprocessing.Queue`` carrying plain dicts, a ``Pipe`` carrying JSON bytes
   packed by the caller, and the recorder's own path (pickle + ``queue.SimpleQueue`` + feeder
   thread + 1 MiB pipe), for a joint-state message and a 1080p JPEG (~200 KB).
2. :func:`nao_lab.log.bench.measure_recorder_cost`: a loop sleeping to absolute deadlines
   records one message of every topic plus a 1080p JPEG every tick, with recording switched on
   and off every second, and reports wake-up lateness p50/p99 of both side by side, plus the
   cost of record() calls. Target: lateness p99 <= 1 ms with logging on.

Usage::

    python tools/bench_recorder.py [--duration 20] [--rate 50] [--json]

Machines are noisy (VM stalls, other processes): compare the on and off columns of one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.log import schemas
from nao_lab.log.bench import measure_recorder_cost, synthetic_jpeg_1080p
from nao_lab.log.recorder import Recorder


def _drain_queue(message_queue: Any) -> None:
    while message_queue.get() is not None:
        pass


def _drain_pipe(connection: Any) -> None:
    while connection.recv_bytes() != b"":
        pass


def _percentiles_ms(samples_ns: list[int]) -> tuple[float, float]:
    values = np.asarray(samples_ns, dtype=float) / 1e6
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def _paced(calls: int, pause_s: float, call: Any) -> list[int]:
    costs = []
    for _ in range(calls):
        start = time.perf_counter_ns()
        call()
        costs.append(time.perf_counter_ns() - start)
        time.sleep(pause_s)
    return costs


def measure_transports(small_calls: int = 1000, image_calls: int = 100) -> dict[str, dict[str, float]]:
    """Caller-side cost [ms] (p50, p99) of each transport, for a small message and a JPEG."""
    context = multiprocessing.get_context("spawn")
    stamp_ns = time.time_ns()
    small = schemas.example_messages(stamp_ns)["/robot/joint_states"]
    jpeg = synthetic_jpeg_1080p()
    results: dict[str, dict[str, float]] = {}

    message_queue = context.Queue()
    consumer = context.Process(target=_drain_queue, args=(message_queue,), daemon=True)
    consumer.start()
    small_ns = _paced(small_calls, 0.0005, lambda: message_queue.put(("/robot/joint_states", stamp_ns, small)))
    image_ns = _paced(image_calls, 0.02, lambda: message_queue.put(("/camera/image", stamp_ns, jpeg)))
    message_queue.put(None)
    consumer.join()
    results["mp.Queue, plain dicts"] = _summary(small_ns, image_ns)

    receiver, sender = context.Pipe(duplex=False)
    consumer = context.Process(target=_drain_pipe, args=(receiver,), daemon=True)
    consumer.start()
    receiver.close()
    small_ns = _paced(small_calls, 0.0005, lambda: sender.send_bytes(json.dumps(small).encode()))
    # A foxglove.CompressedImage packed by the caller: base64 and JSON on the loop's thread.
    image_ns = _paced(image_calls, 0.02, lambda: sender.send_bytes(json.dumps(schemas.compressed_image(stamp_ns, jpeg, "camera")).encode()))
    sender.send_bytes(b"")
    consumer.join()
    results["mp.Pipe, JSON packed by caller"] = _summary(small_ns, image_ns)

    with tempfile.TemporaryDirectory() as directory:
        with Recorder(Path(directory) / "transport.mcap") as recorder:
            small_ns = _paced(small_calls, 0.0005, lambda: recorder.record("/robot/joint_states", stamp_ns, small))
            image_ns = _paced(image_calls, 0.02, lambda: recorder.record_image_jpeg(stamp_ns, jpeg, "camera"))
    results["Recorder (pickle, SimpleQueue, feeder, 1 MiB pipe)"] = _summary(small_ns, image_ns)
    return results


def _summary(small_ns: list[int], image_ns: list[int]) -> dict[str, float]:
    small_p50, small_p99 = _percentiles_ms(small_ns)
    image_p50, image_p99 = _percentiles_ms(image_ns)
    return {"small_p50_ms": small_p50, "small_p99_ms": small_p99, "image_p50_ms": image_p50, "image_p99_ms": image_p99}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="loop time, on and off together [s]")
    parser.add_argument("--rate", type=float, default=50.0, help="loop rate [Hz]")
    parser.add_argument("--no-transports", action="store_true", help="skip the transport comparison")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)

    transports = {} if args.no_transports else measure_transports()
    with tempfile.TemporaryDirectory() as directory:
        report = measure_recorder_cost(directory, duration_s=args.duration, rate_hz=args.rate)
    if args.json:
        print(json.dumps({"transports": transports, "loop": dataclasses.asdict(report)}, indent=2))
        return 0
    if transports:
        print("caller-side cost per call [ms]          small p50  small p99  image p50  image p99")
        for name, row in transports.items():
            print(f"  {name:<38}{row['small_p50_ms']:9.4f}  {row['small_p99_ms']:9.4f}  {row['image_p50_ms']:9.4f}  {row['image_p99_ms']:9.4f}")
        print()
    print(
        f"{args.rate:g} Hz loop, {report.messages_per_tick} records per tick incl. a {report.image_bytes / 1e3:.0f} KB "
        f"JPEG, {report.ticks_on} ticks on / {report.ticks_off} off, interleaved every second"
    )
    print("                         recording off   recording on")
    print(f"  lateness p50 [ms]      {report.lateness_off_p50_ms:13.3f}   {report.lateness_on_p50_ms:12.3f}")
    print(f"  lateness p99 [ms]      {report.lateness_off_p99_ms:13.3f}   {report.lateness_on_p99_ms:12.3f}")
    print(f"  lateness max [ms]      {report.lateness_off_max_ms:13.3f}   {report.lateness_on_max_ms:12.3f}")
    print(f"  record() p50 / p99 [ms]                 {report.record_p50_ms:.4f} / {report.record_p99_ms:.4f}")
    print(f"  record_image_jpeg() p50 / p99 [ms]      {report.image_record_p50_ms:.4f} / {report.image_record_p99_ms:.4f}")
    print(f"  all records of a tick p50 / p99 [ms]    {report.tick_record_p50_ms:.4f} / {report.tick_record_p99_ms:.4f}")
    print(f"  written {report.messages_written} messages, dropped {report.messages_dropped}, {report.write_rate_mb_s:.1f} MB/s, overruns {report.overruns}")
    verdict = "PASS" if report.lateness_on_p99_ms <= 1.0 else "FAIL"
    print(f"  target lateness p99 <= 1 ms with logging on: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
