"""`nao-lab run-trial`: the closed loop from camera to robot, logged to MCAP."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from nao_lab.commands.common import default_output_path, positive_duration, print_json, print_table
from nao_lab.config import load_config
from nao_lab.errors import ConfigError
from nao_lab.trial.factory import ROBOTS, build_trial
from nao_lab.trial.plots import plot_tracking
from nao_lab.log.recorder import Recorder
from nao_lab.trial.runner import TickStatus


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `run-trial`."""
    parser = subparsers.add_parser(
        "run-trial",
        help="run a trial: camera -> tags -> p_b -> controller -> robot, logged to MCAP",
        description="Run a global-position tracking trial and log every message to trials/<UTC>_<name>.mcap. "
        "With no arguments: the embedded default (kinematic mock robot seen by the synthetic camera).",
    )
    parser.add_argument("--config", help="experiment config (default: the embedded configs/default.yaml)")
    parser.add_argument("--robot", default="kinematic", choices=ROBOTS, help="robot backend (default: kinematic)")
    parser.add_argument("--naoqi-url", help="NAOqi address tcp://HOST:PORT for --robot naoqi")
    parser.add_argument("--camera", default="synthetic", help="synthetic, a device index or /dev/videoN, or a video file")
    parser.add_argument("--calibration", help="floor calibration YAML (default: the config's, else the shipped one)")
    parser.add_argument("--duration", type=float, help="seconds (default: the config's, 30)")
    parser.add_argument("--rate", type=float, choices=(50.0, 100.0), help="control rate [Hz] (default: the config's, 50)")
    parser.add_argument("--output", default="trials", metavar="DIR", help="directory of the log (default: trials/)")
    parser.add_argument("--open-loop", action="store_true", help="the open-loop baseline: θ_d and planned footholds")
    parser.add_argument("--seed", type=int, help="seed of the simulated disturbances and camera")
    parser.add_argument("--fast", action="store_true", help="simulated time, as fast as the machine goes (simulated robots)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    parser.set_defaults(run=run)


class _ProgressLine:
    """A live status line on stderr: rewritten in place on a terminal, every 5 s elsewhere."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._next = 0.0

    def __call__(self, status: TickStatus) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + (0.25 if self.tty else 5.0)
        line = (f"t {status.t_s:5.1f}/{status.duration_s:.0f} s  x_b - x_d {1000 * (status.x_base_m - status.x_desired_m):+6.1f} mm  "
                f"step {status.step_index:3d} ({status.stance:5s} s={status.s:.2f})  θ {status.theta_source:9s} "
                f"estimate {status.estimate_mode:12s} overruns {status.overruns}")  # fmt: skip
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        sys.stderr.flush()

    def finish(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def run(args: argparse.Namespace) -> int:
    """Run the trial; exit 0 when it completed, 1 when it aborted."""
    duration = positive_duration(args.duration)
    loaded = load_config(args.config)
    progress = _ProgressLine(enabled=True)
    parts = build_trial(
        loaded, robot_name=args.robot, camera_source=args.camera, calibration_path=args.calibration,
        duration_s=duration, open_loop=args.open_loop, seed=args.seed, realtime=False if args.fast else None,
        naoqi_url=args.naoqi_url, rate_hz=args.rate, on_tick=progress,
    )  # fmt: skip
    output_dir = Path(args.output)
    output_dir.mkdir(parents=True, exist_ok=True)
    log_path = default_output_path(output_dir, loaded.config.name, ".mcap")
    # SIGTERM ends a trial like Ctrl-C: safe stop, valid log
    previous = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        with parts.robot, parts.vision:
            if args.camera == "synthetic" and parts.robot.world_state_provider() is None:
                raise ConfigError(
                    "--camera synthetic renders a simulated world, and this robot publishes none: "
                    "give a real camera (--camera 0) or rehearse with nao-lab fake-naoqi",
                    field="--camera",
                )
            parts.runner.prepare()  # stiffness on, into the start posture; a hot joint refuses here
            with Recorder(log_path, metadata=dict(parts.metadata, robot=_robot_metadata(parts.robot)), attachments=parts.attachments) as recorder:
                parts.runner.recorder = recorder
                result = parts.runner.run()
    finally:
        signal.signal(signal.SIGTERM, previous)
        progress.finish()
    metrics = dict(result.metrics, log_path=str(log_path))
    if result.times_s.size > 1:
        label = "open loop" if args.open_loop else "closed loop"
        figure = plot_tracking(log_path.with_suffix(".png"), result.times_s, result.x_desired_m,
                               [(label, result.x_base_m, result.y_base_m, result.footholds)],
                               f"{loaded.config.name}: trial on {args.robot} / {args.camera}")  # fmt: skip
        metrics["plot_path"] = str(figure)
    if args.json:
        print_json(metrics)
    else:
        m = metrics
        estimate = m["rms_estimate_error_m"]
        rows = [
            ("mode", "open loop" if args.open_loop else "closed loop"),
            ("robot / camera", f"{args.robot} / {args.camera}"),
            ("duration", f"{m['duration_s']:.1f} s, {m['steps']} steps"),
            ("rms x error (2nd half)", f"{m['rms_x_error_m'] * 1000:.2f} mm"),
            ("final x error", f"{m['final_x_error_m'] * 1000:+.2f} mm"),
            ("rms y error (2nd half)", f"{m['rms_y_error_m'] * 1000:.2f} mm"),
            ("max |foothold y error|", f"{m['max_abs_foot_y_error_m'] * 1000:.2f} mm"),
            ("rms estimate error", "n/a (no ground truth)" if estimate is None else f"{estimate * 1000:.2f} mm"),
            ("overruns", str(m["overruns"])),
            ("abort", "none" if m["abort_reason"] is None else f"{m['abort_reason']}: {m['abort_message']}"),
            ("log", m["log_path"]),
            ("figure", m.get("plot_path", "none")),
        ]
        print_table(rows, "nao-lab run-trial: summary")
    if result.abort is not None:
        print(f"nao-lab run-trial: aborted ({result.abort.reason}): {result.abort.message}; the log is complete: {log_path}", file=sys.stderr)
        return 1
    return 0


def _raise_keyboard_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _robot_metadata(robot) -> dict[str, str]:
    info = robot.info()
    return {
        "backend": info.backend,
        "body_id": info.body_id,
        "version": info.version,
        "battery_percent": "n/a" if info.battery_percent is None else f"{info.battery_percent:.0f}",
        "temperatures_c": str(info.temperatures_c),
    }
