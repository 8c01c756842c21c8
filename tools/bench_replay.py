"""Benchmark: how long `nao-lab replay` takes for a 30 s trial log (targets: <= 3 s with the
figures, and `--rerun` at >= 10x real time).

Makes the log with ``nao-lab run-trial --fast --duration 30 --no-dashboard`` (or takes one),
then runs the replay in this process, after the imports (Python start-up is not counted):
the metrics alone (read the log, rebuild the series, score them), and the metrics with the
figures (Fig. 2a/4 and Fig. 2b, PNG and SVG), and the tick-exact re-run through the estimator
and controller (its real-time factor: trial time over the re-run's wall time, reading the
log included). Each is the best of ``--repeat`` runs.

Usage::

    python tools/bench_replay.py [--log TRIAL.mcap] [--duration 30] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

from nao_lab.cli import main as nao_lab_main
from nao_lab.replay.figures import write_trial_figures
from nao_lab.replay.metrics import replay_log
from nao_lab.replay.rerun import rerun_log


def make_log(directory: Path, duration_s: float) -> Path:
    """A trial log of ``duration_s`` in simulated time (the default config)."""
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = nao_lab_main(["run-trial", "--fast", "--duration", str(duration_s), "--output", str(directory), "--json", "--no-dashboard"])
    if code != 0:
        raise SystemExit(f"bench_replay: run-trial exited {code}")
    return Path(json.loads(stdout.getvalue())["log_path"])


def best_of(repeat: int, run) -> float:
    """The shortest wall time of ``repeat`` calls of ``run`` [s]."""
    times = []
    for _ in range(repeat):
        began = time.perf_counter()
        run()
        times.append(time.perf_counter() - began)
    return min(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", help="a trial log to replay (default: make one)")
    parser.add_argument("--duration", type=float, default=30.0, help="length of the log to make [s] (default 30)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each measurement; the best is kept (default 3)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        log = Path(args.log) if args.log else make_log(Path(scratch), args.duration)
        data, _ = replay_log(log)  # warm: the first call imports what replay needs
        write_trial_figures(data, Path(scratch) / "warm")
        metrics_s = best_of(args.repeat, lambda: replay_log(log))
        with_figures_s = best_of(args.repeat, lambda: write_trial_figures(replay_log(log)[0], Path(scratch) / "plots"))
        rerun_s = best_of(args.repeat, lambda: rerun_log(log))
        trial_s = float(data.times_s[-1]) if data.ticks else 0.0
        result = {
            "log": str(log),
            "log_bytes": log.stat().st_size,
            "ticks": data.ticks,
            "trial_s": trial_s,
            "replay_metrics_s": metrics_s,
            "replay_with_figures_s": with_figures_s,
            "target_s": 3.0,
            "rerun_s": rerun_s,
            "rerun_realtime_factor": trial_s / rerun_s,
            "rerun_target_realtime_factor": 10.0,
        }
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"replay of {result['log']} ({result['log_bytes'] / 1e6:.1f} MB, {result['ticks']} ticks, {result['trial_s']:.1f} s):")
        print(f"  metrics alone      {metrics_s:.2f} s")
        print(f"  with the figures   {with_figures_s:.2f} s   (target <= {result['target_s']:.0f} s)")
        print(f"  --rerun            {rerun_s:.2f} s   {result['rerun_realtime_factor']:.0f}x real time (target >= 10x)")
    met = with_figures_s <= result["target_s"] and result["rerun_realtime_factor"] >= result["rerun_target_realtime_factor"]
    return 0 if met else 1


if __name__ == "__main__":  # the recorder's writer process is spawned: guard the entry point
    sys.exit(main())
