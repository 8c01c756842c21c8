"""Benchmark: a full-order simulation (Eq. 15 on the hybrid model) against real time.

Runs `nao-lab simulate --model full-order` for ``--duration`` seconds (10 by default) at
each RK4 step asked for and prints, per step: wall time, real-time ratio, dynamics
evaluations per second, final |x_b - x_d|, the stance sole's drift and |x(T_k+)|.

    python tools/bench_full_order.py [--duration 10] [--dt 0.002 0.001]
"""

from __future__ import annotations

import argparse

from nao_lab.config import load_config
from nao_lab.trial.full_order_simulation import DEFAULT_STEP_S, run_full_order_simulation


def main() -> None:
    """Run and print the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    parser.add_argument("--dt", type=float, nargs="+", default=[DEFAULT_STEP_S], help="RK4 steps to measure [s]")
    args = parser.parse_args()
    loaded = load_config()
    for dt in args.dt:
        result = run_full_order_simulation(loaded, args.duration, dt_s=dt, analyse=False)
        m = result.summary()
        print(
            f"dt {dt * 1e3:.1f} ms: {args.duration:.1f} s simulated in {result.wall_s:.2f} s wall -> "
            f"real-time ratio {args.duration / result.wall_s:.2f}x "
            f"({result.evaluations / result.wall_s:.0f} evaluations/s); "
            f"final x error {m['final_x_error_m']:+.2e} m, stance drift {result.stance_drift_m:.2e} m, "
            f"|x(T_k+)| {' '.join(f'{n:.1e}' for n in result.post_impact_error_norms)}"
        )


if __name__ == "__main__":
    main()
