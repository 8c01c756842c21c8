#!/usr/bin/env python3
"""Benchmark the IK per control tick: p50 and p99 [ms] along a simulated walk.

Each tick solves h_c(q_d) = h_d warm-started from the previous tick, exactly as the
controller does; the first solve from bent knees (a cold start) is reported apart.
The measurement is :func:`nao_lab.trial.bench.measure_ik`, also part of `nao-lab bench`.

    python tools/bench_ik.py [--duration 30] [--json]

Target: p99 <= 1 ms per tick. Exits 1 when it is missed.
"""

from __future__ import annotations

import argparse
import json

from nao_lab.trial.bench import measure_ik


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="walk length [s]")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    stats = measure_ik(args.duration)
    if args.json:
        print(json.dumps(stats, indent=2))
    else:
        print(
            f"IK per tick: p50 {stats['ik_p50_ms']:.3f} ms, p99 {stats['ik_p99_ms']:.3f} ms, max {stats['ik_max_ms']:.3f} ms; "
            f"iterations max {stats['ik_iterations_max']}; cold start from bent knees {stats['ik_cold_start_ms']:.3f} ms"
        )
    return 0 if stats["ik_p99_ms"] <= 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
