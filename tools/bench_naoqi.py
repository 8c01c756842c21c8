"""Per-call latency of the NAOqi backend, against `nao-lab fake-naoqi` or a robot.

Runs a 50 Hz trial-like loop (getAngles, then setAngles or a DCM command, per tick) and
prints the latency of every qi method the backend called, with the loop's tick lateness.

    python tools/bench_naoqi.py                       # starts an emulator in a child process
    python tools/bench_naoqi.py --url tcp://NAO:9559  # a robot (it moves its head slightly)
    python tools/bench_naoqi.py --mode dcm --seconds 20
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from nao_lab.naoqi.backend import NaoqiRobot
from nao_lab.naoqi.emulator_process import FakeNaoqiProcess


def bench(url: str, seconds: float, rate_hz: float, mode: str) -> None:
    """Stream for ``seconds`` at ``rate_hz`` and print the latency table [ms]."""
    with NaoqiRobot(url, command_mode=mode) as robot:
        robot.command(stiffness=1.0, ramp_s=0.5)
        robot.stand()
        robot.drain_call_records()
        q0 = robot.read().positions_rad
        head = robot.joint_names.index("HeadYaw")
        period_s = 1.0 / rate_hz
        ticks = int(seconds * rate_hz)
        lateness_s = np.empty(ticks)
        start_s = time.monotonic()
        for k in range(ticks):
            deadline_s = start_s + k * period_s
            delay_s = deadline_s - time.monotonic()
            if delay_s > 0:
                time.sleep(delay_s)
            lateness_s[k] = time.monotonic() - deadline_s
            robot.read()
            targets = q0.copy()
            targets[head] += 0.1 * math.sin(2.0 * math.pi * 0.5 * k * period_s)
            robot.command(robot.joint_names, targets)
        robot.command(robot.joint_names, q0)
        summary = robot.latency_summary()
    print(f"{ticks} ticks at {rate_hz:g} Hz, command mode {mode}, {url}")
    print(f"{'method':34s} {'calls':>6s} {'median':>8s} {'p95':>8s} {'max':>8s} {'failed':>6s}  [ms]")
    for method, stats in sorted(summary.items()):
        print(f"{method:34s} {stats.count:6d} {stats.median_s * 1e3:8.3f} {stats.p95_s * 1e3:8.3f} {stats.max_s * 1e3:8.3f} {stats.failures:6d}")
    print(f"{'tick lateness':34s} {ticks:6d} {np.median(lateness_s) * 1e3:8.3f} {np.percentile(lateness_s, 95) * 1e3:8.3f} {lateness_s.max() * 1e3:8.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", help="NAOqi address; default: start `nao-lab fake-naoqi` on a free port")
    parser.add_argument("--seconds", type=float, default=10.0, help="loop length [s] (default 10)")
    parser.add_argument("--rate", type=float, default=50.0, help="loop rate [Hz] (default 50)")
    parser.add_argument("--mode", choices=("almotion", "dcm"), default="almotion", help="command mode")
    args = parser.parse_args()
    if args.url:
        bench(args.url, args.seconds, args.rate, args.mode)
        return
    with FakeNaoqiProcess() as emulator:
        bench(emulator.url, args.seconds, args.rate, args.mode)


if __name__ == "__main__":
    main()
