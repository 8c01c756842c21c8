"""`nao-lab run-trial`: the closed loop from camera to robot, logged to MCAP."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from nao_lab import status as messages
from nao_lab.commands.camera_stamps import add_camera_stamps
from nao_lab.commands.common import default_output_path, positive_duration, print_json, print_table, writable_dir, writable_file
from nao_lab.config import load_config
from nao_lab.errors import ConfigError, LogReadError, NaoLabError, RecorderError
from nao_lab.log.reader import is_truncated
from nao_lab.log.recorder import Recorder
from nao_lab.log.recover import recover_in_place
from nao_lab.trial.checklist import format_item
from nao_lab.trial.disk import check_room
from nao_lab.trial.factory import ROBOTS, build_trial
from nao_lab.trial.foxglove_live import DEFAULT_FOXGLOVE_PORT, load_foxglove
from nao_lab.trial.outcome import TickStatus, TrialResult
from nao_lab.trial.plots import plot_tracking


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `run-trial`."""
    parser = subparsers.add_parser(
        "run-trial",
        description="Run a global-position tracking trial and log every message to trials/<UTC>_<name>.mcap. "
        "With no arguments: the embedded default (kinematic mock robot seen by the synthetic camera).",
    )
    parser.add_argument("--config", help="experiment config (default: the embedded configs/default.yaml)")
    parser.add_argument("--robot", default="kinematic", choices=ROBOTS, help="robot backend (default: kinematic)")
    parser.add_argument("--naoqi-url", help="NAOqi address tcp://HOST:PORT for --robot naoqi")
    parser.add_argument(
        "--camera",
        default="synthetic",
        help="synthetic, mujoco (the webcam rendered by MuJoCo from --robot mujoco's scene; with --fast), a device index or /dev/videoN, a video file or an image folder",
    )
    parser.add_argument(
        "--fps",
        type=float,
        help="the camera's frame rate [Hz]: a device's, the synthetic camera's, an image folder's played in name order "
        "(default: the config's trial.camera_fps, 30; a video file keeps its own)",
    )
    add_camera_stamps(parser)
    parser.add_argument("--calibration", help="floor calibration YAML (default: the config's, else the shipped one)")
    parser.add_argument(
        "--layout", metavar="FILE", help="marker layout YAML the calibration was made from (default: the config's, else the one the calibration carries)"
    )
    parser.add_argument("--duration", type=float, help="seconds (default: the config's, 30)")
    parser.add_argument("--rate", type=float, choices=(50.0, 100.0), help="control rate [Hz] (default: the config's, 50)")
    parser.add_argument("--output", default="trials", metavar="DIR", help="directory of the log (default: trials/)")
    parser.add_argument("--open-loop", action="store_true", help="the open-loop baseline: θ_d and planned footholds")
    parser.add_argument("--seed", type=int, help="seed of the simulated disturbances and camera")
    parser.add_argument("--fast", action="store_true", help="simulated time, as fast as the machine goes (simulated robots)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    parser.add_argument(
        "--dashboard",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="serve the live status dashboard while the trial runs (default: on, on 127.0.0.1)",
    )
    parser.add_argument(
        "--render", action="store_true", help="--robot mujoco: also render the trial offscreen, after it, to <log>.mp4 (where the machine can render)"
    )
    parser.add_argument(
        "--dashboard-port", type=int, metavar="PORT", help=f"port of the dashboard (default {DEFAULT_DASHBOARD_PORT}, or a free one when that is taken)"
    )
    parser.add_argument(
        "--foxglove",
        nargs="?",
        type=int,
        const=DEFAULT_FOXGLOVE_PORT,
        metavar="PORT",
        help=f"also serve the trial live to Foxglove or Lichtblick on ws://127.0.0.1:PORT (default {DEFAULT_FOXGLOVE_PORT}; 0: a free one): "
        "the log's topics, for the shipped layout (needs nao-lab[foxglove])",
    )
    parser.add_argument(
        "--save-video",
        metavar="OUT.mp4",
        help="also record the camera's frames as the tracker saw them, at the camera's rate (mp4v), for nao-lab track and --camera",
    )
    parser.set_defaults(run=run)


#: The dashboard's port when none is given.
DEFAULT_DASHBOARD_PORT = 8765

#: Exit codes: the trial completed (a recording that ended early included), it was aborted by
#: the safety envelope or a fault, or its safe stop was not confirmed; bad input (from the
#: CLI); interrupted by Ctrl-C or SIGTERM (and the robot's stand confirmed).
EXIT_COMPLETED, EXIT_ABORTED, EXIT_INTERRUPTED = 0, 1, 130
#: Room for the move into the start posture and the stop, beyond the planned duration [s].
_LOG_MARGIN_S = 30.0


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
        frames = "frames  --" if status.frame_share is None else f"frames {100 * status.frame_share:3.0f}%"
        line = (
            f"t {status.t_s:5.1f}/{status.duration_s:.0f} s  x_b - x_d {1000 * (status.x_base_m - status.x_desired_m):+6.1f} mm  "
            f"step {status.step_index:3d} ({status.stance:5s} s={status.s:.2f})  θ {status.theta_source:8s} "
            f"estimate {status.estimate_mode:12s} lost {status.lost_ticks}  {frames}  overruns {status.overruns}"
        )
        if status.refused_landings:
            line += f"  LANDINGS REFUSED (weight not moved): {status.refused_landings}"
        if status.degraded:
            line += "  DEGRADED: " + "; ".join(status.degraded)
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        sys.stderr.flush()

    def finish(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def run(args: argparse.Namespace) -> int:
    """Run the trial; exit 0 when it completed, 1 when it aborted, 130 when interrupted."""
    duration = positive_duration(args.duration)
    loaded = load_config(args.config)
    if args.dashboard_port is not None and not 0 <= args.dashboard_port <= 65535:
        raise ConfigError(f"--dashboard-port {args.dashboard_port} is out of range 0..65535", field="--dashboard-port")
    if args.render and args.robot != "mujoco":
        raise ConfigError("--render draws the MuJoCo physics robot: give --robot mujoco", field="--render")
    if args.render:
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering: MuJoCo picks its GL when first imported
    output_dir = writable_dir(args.output, "--output")  # a log that cannot be written is refused before the robot is reached
    if args.save_video and Path(args.save_video).suffix.lower() != ".mp4":
        raise ConfigError(f"--save-video {args.save_video}: name an .mp4 file (the camera is recorded as MPEG-4, mp4v)", field="--save-video")
    save_video = str(writable_file(args.save_video, "--save-video")) if args.save_video else None
    if args.foxglove is not None:
        load_foxglove()  # without the SDK: exit 2 with the install command, before anything starts
    progress = _ProgressLine(enabled=True)
    # built first: a bad input is refused, in one line, before anything starts
    parts = build_trial(
        loaded,
        robot_name=args.robot,
        camera_source=args.camera,
        calibration_path=args.calibration,
        layout_path=args.layout,
        duration_s=duration,
        open_loop=args.open_loop,
        seed=args.seed,
        realtime=False if args.fast else None,
        naoqi_url=args.naoqi_url,
        rate_hz=args.rate,
        on_tick=progress,
        live_view=args.dashboard,
        camera_fps=args.fps,
        camera_stamps=args.camera_stamps,
        video_path=save_video,
    )
    video = None
    if args.render:
        from nao_lab.robot.mujoco_video import MujocoVideo

        video = MujocoVideo(parts.robot)  # keeps a pose per frame during the trial; draws after it

        def tick(status: TickStatus) -> None:
            progress(status)
            video.sample(status.t_s)

        parts.runner.on_tick = tick
    # room for the log at the rate trials here have logged (exit 2 before anything moves)
    parts.runner.log_rate_bytes_s = check_room(output_dir, parts.runner.settings.duration_s + _LOG_MARGIN_S, loaded.config.trial.disk_reserve_s)
    # Ctrl-C and SIGTERM ask for the safe stop from here to the end, never interrupt it
    with parts.runner.signals, contextlib.ExitStack() as stack:
        if args.foxglove is not None:  # first: the port Foxglove proposes is the dashboard's default, which gives way
            parts.runner.foxglove = stack.enter_context(_foxglove(args.foxglove))
        dashboard = None
        if args.dashboard:
            dashboard = stack.enter_context(_dashboard(args, output_dir))
            parts.runner.dashboard = dashboard.feed
            parts.runner.stop_event = dashboard.feed.estop  # the page's e-stop
            parts.runner.dashboard_alive = lambda: dashboard.running  # no server, no remote e-stop: a safe stop
        code = _run(args, loaded, parts, progress, output_dir, dashboard, video)
        parts.runner.publish_ending(code)
        return code


def _dashboard(args: argparse.Namespace, output_dir: Path):
    """The dashboard server for this trial (its own process), started and its URL printed.

    The default port, when taken (another trial, `nao-lab dashboard`), gives way to a free
    one; a port the user asked for must be free.
    """
    from nao_lab.dashboard.server import DashboardPortInUse, DashboardServer

    chosen = args.dashboard_port is not None
    # the default port: a look first (a server process costs seconds to start)
    port = args.dashboard_port if chosen else DEFAULT_DASHBOARD_PORT if _port_free(DEFAULT_DASHBOARD_PORT) else 0
    server = DashboardServer(port=port, trials_dir=output_dir)
    try:
        server.start()
    except DashboardPortInUse:
        if chosen:
            raise
        # taken after the look (two trials started together both saw it free)
        server = DashboardServer(port=0, trials_dir=output_dir)
        server.start()
    print(f"nao-lab run-trial: dashboard on {server.url}", file=sys.stderr, flush=True)
    return server


def _foxglove(port: int):
    """The Foxglove server for this trial, started and its URL printed."""
    from nao_lab.log.foxglove import foxglove_layout_path
    from nao_lab.trial.foxglove_live import FoxgloveLive

    live = FoxgloveLive(port=port)
    print(f"nao-lab run-trial: Foxglove live on {live.url} (layout: {foxglove_layout_path()})", file=sys.stderr, flush=True)
    return live


def _port_free(port: int) -> bool:
    import socket

    with socket.socket() as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _run(args: argparse.Namespace, loaded, parts, progress, output_dir: Path, dashboard, video=None) -> int:
    log_path = default_output_path(output_dir, loaded.config.name, ".mcap")
    recorder = None
    try:
        with parts.robot, parts.vision:
            if args.camera == "synthetic" and parts.ground_truth.provider() is None:
                raise ConfigError(
                    "--camera synthetic renders a simulated world, and this robot publishes none: "
                    "give a real camera (--camera 0) or rehearse with nao-lab fake-naoqi",
                    field="--camera",
                )
            # the log opens first: it records the start (checks, wake-up, the move into the start posture)
            recorder = Recorder(log_path, metadata=dict(parts.metadata, robot=_robot_metadata(parts.robot)), attachments=parts.attachments)
            try:
                parts.runner.recorder = recorder
                if dashboard is not None:
                    dashboard.feed.publish(_trial_message(args, loaded, parts))
                try:
                    parts.runner.start_up()  # a hot joint, a low battery or the fall manager off refuse here
                except NaoLabError as error:
                    # refused (or Ctrl-C in the checklist) with the start logged: say where
                    error.args = (f"{error}; the start is logged in {log_path}",)
                    raise
                _print_checklist(parts.runner.checklist)
                result = parts.runner.run()
            finally:
                log_problem = _close_log(recorder)
            result.metrics["log_messages_dropped"] = recorder.messages_dropped + recorder.messages_lost_after_failure
            result.metrics["log_problem"] = log_problem
    finally:
        progress.finish()
    return _report(args, loaded, result, log_path, video)


def _close_log(recorder: Recorder) -> str | None:
    """Close the log; when its writer failed (killed, a full disk) the file is cut short:
    recover it in place, keeping every complete message. What went wrong, or None."""
    problem = None
    try:
        recorder.close()
    except RecorderError as error:
        problem = str(error)
    if recorder.failure is not None:
        problem = problem or str(recorder.failure)
    try:
        if problem is None and not is_truncated(recorder.path):
            return None
        report = recover_in_place(recorder.path)
    except (OSError, LogReadError) as error:
        print(
            f"nao-lab run-trial: the log {recorder.path} could not be closed ({error}); free some space and run "
            f"nao-lab recover {recorder.path} --output FIXED.mcap",
            file=sys.stderr,
        )
        return f"{problem}; not recovered: {error}"
    print(
        f"nao-lab run-trial: the log writer failed ({problem}); the log was recovered in place with {report.message_count} messages: {recorder.path}",
        file=sys.stderr,
    )
    return problem


def _report(args: argparse.Namespace, loaded, result: TrialResult, log_path: Path, video) -> int:
    """The summary (table or JSON), the figure, and the ending's line; the exit code."""
    metrics = dict(result.metrics, log_path=str(log_path))
    if result.times_s.size > 1:
        label = "open loop" if args.open_loop else "closed loop"
        if not result.ground_truth:
            label += " (estimate p_b)"
        figure = plot_tracking(
            log_path.with_suffix(".png"),
            result.times_s,
            result.x_desired_m,
            [(label, result.x_base_m, result.y_base_m, result.footholds)],
            f"{loaded.config.name}: trial on {args.robot} / {args.camera}",
        )
        metrics["plot_path"] = str(figure)
    if video is not None:
        metrics["video_path"] = _render(video, log_path.with_suffix(".mp4"))
    if args.save_video:
        metrics["camera_video_path"] = args.save_video
    # the trial's summary beside its log, for the dashboard's list of trials and for reports
    summary_path = log_path.with_suffix(".json")
    try:
        summary_path.write_text(json.dumps(dict(metrics, open_loop=bool(args.open_loop), robot=args.robot, camera=args.camera), indent=2, default=float) + "\n")
    except OSError as error:  # a full disk: the summary is printed all the same
        print(f"nao-lab run-trial: cannot write {summary_path}: {error}", file=sys.stderr)
    if args.json:
        print_json(metrics)
    else:
        print_table(_summary_rows(metrics, args), "nao-lab run-trial: summary")
    if result.camera_ended:
        print(f"nao-lab run-trial: the camera's recording ended at t = {metrics['duration_s']:.1f} s; the trial stopped there.", file=sys.stderr)
    stop = result.stop
    confirmed = stop is not None and stop.standing is True
    log_state = "the log is complete" if not metrics.get("log_problem") else "the log holds what was written before the failure"
    if result.abort is None:
        ending = "completed" if not result.camera_ended else "completed (the recording ended)"
        if metrics["degraded"]:
            ending += " degraded (" + "; ".join(metrics["degraded_reasons"]) + ")"
    else:
        ending = f"{'interrupted' if result.abort.reason == 'interrupted' else 'aborted'} ({result.abort.reason}): {result.abort.message}"
    print(f"nao-lab run-trial: {ending}; {stop.summary if stop else 'no stop was made'}; {log_state}: {log_path}", file=sys.stderr)
    if not confirmed:
        return EXIT_ABORTED
    if result.abort is None:
        return EXIT_COMPLETED
    return EXIT_INTERRUPTED if result.abort.reason == "interrupted" else EXIT_ABORTED


def _summary_rows(m: dict, args: argparse.Namespace) -> list[tuple[str, str]]:
    """The summary table; figures computed from p_b are marked when there is no ground truth."""
    p_b = "" if m["ground_truth"] else " (estimate)"

    def mm(value: float | None, sign: str = "") -> str:
        return "n/a" if value is None or value != value else f"{value * 1000:{sign}.2f} mm"

    def ms(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.1f} ms"

    share = f"{m['frames_processed']} of {m['frames_captured']}"
    if m["frames_captured"]:
        share += f" ({100 * m['frames_processed'] / m['frames_captured']:.0f} %)"
    return [
        ("mode", "open loop" if args.open_loop else "closed loop"),
        ("robot / camera", f"{args.robot} / {args.camera}"),
        ("duration", f"{m['duration_s']:.1f} s, {m['steps']} steps" + (" (camera ended)" if m["camera_ended"] else "")),
        ("metrics window", m["metrics_window"]),
        ("rms x error" + p_b, mm(m["rms_x_error_m"])),
        ("max |x error|" + p_b, mm(m["max_abs_x_error_m"])),
        ("final x error" + p_b, mm(m["final_x_error_m"], "+")),
        ("rms y error" + p_b, mm(m["rms_y_error_m"])),
        ("max |foothold y error|" + p_b, mm(m["max_abs_foot_y_error_m"])),
        ("rms estimate error", "n/a (no ground truth)" if m["rms_estimate_error_m"] is None else mm(m["rms_estimate_error_m"])),
        ("camera frames processed", share),
        ("lost ticks", str(m["lost_ticks"])),
        ("frame to command p50 / p99", f"{ms(m['frame_to_command_p50_ms'])} / {ms(m['frame_to_command_p99_ms'])}"),
        ("loop lateness p99 / max", f"{ms(m['loop_lateness_p99_ms'])} / {ms(m['loop_lateness_max_ms'])}"),
        ("overruns", str(m["overruns"])),
        ("degraded", "; ".join(m["degraded_reasons"]) if m["degraded"] else "no"),
        ("priorities", f"loop {m['priorities']['loop']}, vision {m['priorities']['vision']}"),
        ("real-time factor", "n/a" if m["realtime_factor"] is None else f"{m['realtime_factor']:.2f}x"),
        ("abort", "none" if m["abort_reason"] is None else f"{m['abort_reason']}: {m['abort_message']}"),
        ("log", m["log_path"]),
        ("figure", m.get("plot_path", "none")),
        *((("video", m["video_path"] or "none (this machine cannot render)"),) if "video_path" in m else ()),
        *((("camera video", m["camera_video_path"]),) if "camera_video_path" in m else ()),
    ]


def _trial_message(args: argparse.Namespace, loaded, parts) -> dict:
    """The dashboard's description of this trial: robot, camera, the path in the image."""
    import numpy as np

    duration_s = parts.runner.settings.duration_s
    info = parts.robot.info()
    emulated = info.emulated  # what the robot reports (nao-lab fake-naoqi says it is an emulator)
    runner = parts.runner
    times_s = np.linspace(0.0, duration_s, 31)
    path_world = np.column_stack([[loaded.xd.position(t) for t in times_s], np.zeros_like(times_s), np.zeros_like(times_s)])
    calibration = parts.calibration
    return messages.trial(
        info.backend,
        info.body_id,
        args.camera,
        tuple(calibration.image_size),
        duration_s,
        runner.settings.rate_hz,
        calibration.world_to_image(path_world),
        loaded.config.name,
        emulated,
    )


def _render(video, path: Path) -> str | None:
    """The trial's video, drawn now that the trial is over; None (and one line why) where this
    machine cannot render: the trial and its log are complete either way."""
    from nao_lab.robot.mujoco_video import RenderError

    print(f"nao-lab run-trial: rendering {video.frames} frames to {path}", file=sys.stderr, flush=True)
    try:
        return str(video.write(path))
    except RenderError as error:
        print(f"nao-lab run-trial: no video: {error}", file=sys.stderr)
        return None


def _print_checklist(items) -> None:
    """The pre-trial checklist on stderr, before the robot moves (a failed item warns)."""
    if not items:
        return
    failed = sum(not item.ok for item in items)
    print(f"nao-lab run-trial: pre-trial checklist ({'all ok' if not failed else f'{failed} to look at'}):", file=sys.stderr)
    for item in items:
        print(f"  {format_item(item)}", file=sys.stderr)
    sys.stderr.flush()


def _robot_metadata(robot) -> dict[str, str]:
    info = robot.info()
    return {
        "backend": info.backend,
        "body_id": info.body_id,
        "emulated": "true" if info.emulated else "false",
        "version": info.version,
        "battery_percent": "n/a" if info.battery_percent is None else f"{info.battery_percent:.0f}",
        "temperatures_c": str(info.temperatures_c),
        "landing": info.landing,
    }
