"""`nao-lab bench`: what this machine makes of a trial's hot paths, measured side by side.

Users run it to check their lab laptop. Each number is a median unless its name says
otherwise; the vision comparison runs both pipelines on the same frames in the same run.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nao_lab import status as messages
from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.model.nao_model import NaoModel
from nao_lab.trial.browser_load import BrowserLoadReport
from nao_lab.trial.capture_lead import CaptureLead
from nao_lab.trial.metrics import percentiles_ms
from nao_lab.trial.outcome import TrialResult
from nao_lab.trial.simulate import run_simulation

#: The walk the vision measurements film: brisk (0.2 m/s), so that the frames cover the path
#: from x = -0.1 m to ~1 m (ScriptedWalk arguments).
VISION_WALK = {"start_x_m": -0.1, "step_length_m": 0.06, "step_duration_s": 0.3}
#: Camera rate of the filmed walk [Hz].
VISION_FPS_HZ = 30.0


def _filmed_walk(seed: int):
    """A simulated clock and the default synthetic camera over :data:`VISION_WALK` driven by it."""
    from nao_lab.vision.scenes import ScriptedWalk
    from nao_lab.vision.synthetic_camera import SyntheticCamera

    clock = SimClock(start_ns=0)
    return clock, SyntheticCamera(ScriptedWalk(clock.now_ns, **VISION_WALK), clock.now_ns, seed=seed)


def _advance_to_frame(clock: SimClock, index: int, fps_hz: float) -> None:
    clock.advance_ns(int(round(index * 1e9 / fps_hz)) - clock.now_ns())


def _stats_ms(samples_ms: list[float]) -> dict:
    samples = np.asarray(samples_ms, dtype=float)
    return {"median_ms": float(np.median(samples)), "p95_ms": float(np.percentile(samples, 95)), "mean_ms": float(samples.mean())}


def measure_render_ms(frames: int = 120, seed: int = 1, fps_hz: float = VISION_FPS_HZ) -> dict:
    """Time to render one synthetic 1080p frame of the default camera over a walk [ms].

    Each frame is :meth:`SyntheticCamera.read` of a new world state (both feet move: the stance
    foot's heading wobbles), with the default sensor effects. One frame is rendered before the
    timed ones so that one-off start-up costs are not counted. Two figures, as a trial's
    pipelines render: ``median_ms`` from the capture to the image, with the frame's exposed
    background prepared ahead (:meth:`SyntheticCamera.prepare`, while the pipeline waits for
    the capture); ``total_median_ms`` with that preparation counted too.

    Returns:
        {"median_ms", "p95_ms", "mean_ms", "total_median_ms", "total_p95_ms", "frames"}.
    """
    clock, camera = _filmed_walk(seed)
    times_ms, totals_ms = [], []
    with camera:
        camera.read()
        for index in range(1, frames + 1):
            _advance_to_frame(clock, index, fps_hz)
            began = time.perf_counter()
            camera.prepare(camera.frame_index)
            prepared = time.perf_counter()
            camera.read()
            done = time.perf_counter()
            times_ms.append((done - prepared) * 1e3)
            totals_ms.append((done - began) * 1e3)
    return {**_stats_ms(times_ms), "total_median_ms": float(np.median(totals_ms)), "total_p95_ms": float(np.percentile(totals_ms, 95)), "frames": frames}


class _TrackingScore:
    """Time per frame and errors against the ground truth of one tracker on stance feet."""

    def __init__(self) -> None:
        self.times_ms: list[float] = []
        self.position_errors_m: list[float] = []
        self.yaw_errors_rad: list[float] = []
        self.scored = 0
        self.missed = 0

    def score(self, observations: dict, truth) -> None:
        for side, observation in observations.items():
            foot = truth.feet[side]
            if foot.z_m > 1e-9 or not foot.visible:
                continue  # a swinging foot is off its tag plane; a hidden tag cannot be found
            self.scored += 1
            if not observation.detected:
                self.missed += 1
                continue
            self.position_errors_m.append(math.hypot(observation.x_m - foot.x_m, observation.y_m - foot.y_m))
            self.yaw_errors_rad.append(math.remainder(observation.yaw_rad - foot.yaw_rad, math.tau))

    def summary(self) -> dict:
        def rms(values: list[float]) -> float:
            return float(np.sqrt(np.mean(np.square(values)))) if values else float("nan")

        result = {
            "position_rms_mm": 1e3 * rms(self.position_errors_m),
            "position_max_mm": 1e3 * max(self.position_errors_m, default=float("nan")),
            "yaw_rms_deg": math.degrees(rms(self.yaw_errors_rad)),
            "stance_feet_scored": self.scored,
            "stance_feet_missed": self.missed,
        }
        if self.times_ms:
            result.update(_stats_ms(self.times_ms))
        return result


def compare_foot_tracking(frames: int = 40, seed: int = 1, calibration=None, fps_hz: float = VISION_FPS_HZ) -> dict:
    """Full-frame vs ROI-tracked foot tracking on the same synthetic 1080p frames, side by side.

    The default synthetic camera films :data:`VISION_WALK`. Each frame goes to both trackers, in
    alternating order (so that cache and clock-frequency effects hit both alike); they share the
    same two detectors (quad_decimate 2 for full frames, 1 for
    crops, the trial's settings), so they differ only in ROI tracking. Each is timed per frame
    (detect + pose, BGR frame in; rendering is not timed) and scored against the ground truth on
    flat, visible (stance) feet. A third, untimed tracker with the floor homography only (no
    tag-height correction) is scored on the same frames for comparison.

    Args:
        frames: Frames to render and track.
        seed: Synthetic camera seed.
        calibration: Floor calibration of the trackers; None: calibrate from the first frame
            (with the camera's true intrinsics).
        fps_hz: Camera rate of the walk [Hz].

    Returns:
        {"frames", "image_size", "calibration_rms_mm", "check_markers_rms_mm", "full", "roi",
        "floor_homography", "roi_searches", "speedup_full_over_roi_median"}; "full", "roi" and
        "floor_homography" hold accuracy (position_rms_mm, position_max_mm, yaw_rms_deg,
        stance_feet_scored, stance_feet_missed) and, but for the floor homography, times
        (median_ms, p95_ms, mean_ms).
    """
    from nao_lab.vision.calibration import calibrate_floor
    from nao_lab.vision.detector import TagDetector
    from nao_lab.vision.foot_tracker import FootTracker, RoiTracking

    clock, camera = _filmed_walk(seed)
    scores = {"full": _TrackingScore(), "roi": _TrackingScore(), "floor": _TrackingScore()}
    searches = {"roi": 0, "full": 0, "none": 0}
    with camera, TagDetector(quad_decimate=2.0) as full_detector, TagDetector(quad_decimate=1.0) as roi_detector:
        frame = camera.read()
        if calibration is None:
            calibration = calibrate_floor(full_detector.detect(frame.image), camera.layout, frame.image_size, camera.camera.intrinsics)
        detectors = {"full_detector": full_detector, "roi_detector": roi_detector}
        trackers = {
            "full": FootTracker(calibration, camera.feet, roi=RoiTracking(enabled=False), **detectors),
            "roi": FootTracker(calibration, camera.feet, **detectors),
            "floor": FootTracker(calibration, camera.feet, method="floor", **detectors),
        }
        for index in range(frames):
            if index:
                _advance_to_frame(clock, index, fps_hz)
                frame = camera.read()
            for name in ("full", "roi") if index % 2 == 0 else ("roi", "full"):
                began = time.perf_counter()
                observations = trackers[name].update(frame)
                scores[name].times_ms.append((time.perf_counter() - began) * 1e3)
                scores[name].score(observations, frame.ground_truth)
                if name == "roi":
                    for observation in observations.values():
                        searches[observation.search] += 1
            scores["floor"].score(trackers["floor"].update(frame), frame.ground_truth)
    results = {
        "frames": frames,
        "image_size": list(frame.image_size),
        "calibration_rms_mm": calibration.rms_mm,
        "check_markers_rms_mm": calibration.check_rms_mm,
        "full": scores["full"].summary(),
        "roi": scores["roi"].summary(),
        "floor_homography": scores["floor"].summary(),
        "roi_searches": searches,
    }
    results["speedup_full_over_roi_median"] = results["full"]["median_ms"] / results["roi"]["median_ms"]
    return results


def measure_vision(frames: int = 40) -> dict:
    """Foot tracking per 1080p frame with two foot tags: full frame vs ROI-tracked [ms], [mm], [deg].

    :func:`compare_foot_tracking` with the shipped calibration (the one trials on the synthetic
    camera use): both trackers on the same frames, alternating, with the same detectors.
    """
    from nao_lab.vision.calibration import default_calibration

    comparison = compare_foot_tracking(frames, seed=1, calibration=default_calibration())
    full, tracked = comparison["full"], comparison["roi"]
    return {
        "vision_full_frame_ms": full["median_ms"],
        "vision_tracked_ms": tracked["median_ms"],
        "vision_speedup": comparison["speedup_full_over_roi_median"],
        "vision_full_frame_rms_mm": full["position_rms_mm"],
        "vision_tracked_rms_mm": tracked["position_rms_mm"],
        "vision_full_frame_yaw_rms_deg": full["yaw_rms_deg"],
        "vision_tracked_yaw_rms_deg": tracked["yaw_rms_deg"],
    }


def measure_ik(duration_s: float = 20.0) -> dict:
    """IK time per control tick along a closed-loop walk, warm-started as the controller does [ms]."""
    loaded = load_config()
    result = run_simulation(loaded, duration_s=duration_s)
    model = NaoModel()
    ik = StanceIK(model, tolerance=loaded.config.controller.ik_tolerance, max_iterations=loaded.config.controller.ik_max_iterations)
    first = result.outputs[0]
    began = time.perf_counter()
    ik.solve(first.h_desired, first.stance, first.transform_stance_sole_to_world, bent_knee_joints(model))
    cold_ms = (time.perf_counter() - began) * 1e3
    joints = first.joint_targets_rad
    times, iterations = [], []
    for output in result.outputs:
        began = time.perf_counter()
        solution = ik.solve(output.h_desired, output.stance, output.transform_stance_sole_to_world, joints)
        times.append((time.perf_counter() - began) * 1e3)
        iterations.append(solution.iterations)
        joints = solution.joint_positions_rad
    return {
        "ik_p50_ms": float(np.percentile(times, 50)),
        "ik_p99_ms": float(np.percentile(times, 99)),
        "ik_max_ms": float(np.max(times)),
        "ik_iterations_max": int(max(iterations)),
        "ik_cold_start_ms": cold_ms,
    }


def measure_trial_loop(duration_s: float = 10.0, segments: int = 8) -> dict:
    """Live (real-time) default trials with logging off, logging on, logging on with the
    dashboard serving three browsers, and logging on with the Foxglove server serving one
    client subscribed to every channel, in turn: wake-up lateness, overruns, frame-to-command
    latency [ms].

    The time is split into ``segments`` trials that cycle through the four set-ups, so that
    every figure sees the same machine in the same run. Without ``foxglove-sdk`` the Foxglove
    set-up is left out and its keys are None.
    """
    from nao_lab.dashboard.server import DashboardServer
    from nao_lab.log.reader import message_bytes_per_s
    from nao_lab.log.recorder import Recorder
    from nao_lab.trial.factory import build_trial

    setups = ("off", "on", "dashboard", "foxglove") if _foxglove_installed() else ("off", "on", "dashboard")
    lateness: dict[str, list[np.ndarray]] = {setup: [] for setup in setups}
    frame_to_command: list[np.ndarray] = []
    overruns = 0
    rms_x: list[float] = []
    share: list[tuple[int, int]] = []
    log_rates: list[float] = []
    segment_s = max(2.0, duration_s / max(1, segments))
    with tempfile.TemporaryDirectory() as directory:
        for k in range(max(len(setups), segments)):
            setup = setups[k % len(setups)]
            with contextlib.ExitStack() as stack:
                feed = None
                if setup == "dashboard":
                    server = stack.enter_context(DashboardServer(port=0, trials_dir=directory))
                    stack.enter_context(_Browsers(server.url, 3))
                    feed = server.feed
                parts = build_trial(load_config(), duration_s=segment_s, realtime=True, seed=k, dashboard=feed, stop_event=None if feed is None else feed.estop)
                if setup == "foxglove":
                    from nao_lab.trial.foxglove_live import FoxgloveLive

                    parts.runner.foxglove = stack.enter_context(FoxgloveLive(port=0))
                    stack.enter_context(_FoxgloveClient(parts.runner.foxglove.url))
                with parts.robot, parts.vision:
                    if setup != "off":
                        recorder = stack.enter_context(Recorder(Path(directory) / f"bench_{k}.mcap", metadata=parts.metadata, attachments=parts.attachments))
                        parts.runner.recorder = recorder
                    result = parts.runner.run()
            if setup != "off":
                log_rates.append(message_bytes_per_s(Path(directory) / f"bench_{k}.mcap"))
            lateness[setup].append(result.lateness_ms)
            frame_to_command.append(result.frame_to_command_ms)
            overruns += result.overruns
            rms_x.append(result.metrics["rms_x_error_m"])
            share.append((result.metrics["frames_processed"], result.metrics["frames_captured"]))
    on, off, dashboard = (percentiles_ms(np.concatenate(lateness[setup])) for setup in ("on", "off", "dashboard"))
    foxglove = percentiles_ms(np.concatenate(lateness["foxglove"])) if "foxglove" in lateness else {"p50": None, "p99": None, "max": None}
    f2c = percentiles_ms(np.concatenate(frame_to_command))
    processed, captured = (sum(v) for v in zip(*share))
    return {
        "loop_lateness_p50_ms": on["p50"],
        "loop_lateness_p99_ms": on["p99"],
        "loop_lateness_max_ms": on["max"],
        "loop_lateness_p50_ms_logging_off": off["p50"],
        "loop_lateness_p99_ms_logging_off": off["p99"],
        "loop_lateness_max_ms_logging_off": off["max"],
        "loop_lateness_p50_ms_dashboard": dashboard["p50"],
        "loop_lateness_p99_ms_dashboard": dashboard["p99"],
        "loop_lateness_max_ms_dashboard": dashboard["max"],
        "loop_lateness_p50_ms_foxglove": foxglove["p50"],
        "loop_lateness_p99_ms_foxglove": foxglove["p99"],
        "loop_lateness_max_ms_foxglove": foxglove["max"],
        "loop_overruns": int(overruns),
        "frame_to_command_p50_ms": f2c["p50"],
        "frame_to_command_p99_ms": f2c["p99"],
        "trial_frames_processed_share": processed / captured if captured else None,
        "trial_rms_x_error_m": float(np.mean(rms_x)),
        "log_bytes_per_s": float(np.median(log_rates)) if log_rates else None,
    }


class _ClientProcess:
    """A bench client in a process of its own, started on entry and stopped on exit."""

    def __init__(self, target, *args):
        import multiprocessing

        context = multiprocessing.get_context("spawn")
        self._stop = context.Event()
        self._process = context.Process(target=target, args=(*args, self._stop), daemon=True)

    def __enter__(self):
        self._process.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.kill()


class _Browsers(_ClientProcess):
    """``count`` dashboard clients in a process of their own, as browsers would be: each holds
    the WebSocket open and fetches the camera image five times a second."""

    def __init__(self, url: str, count: int):
        super().__init__(_browse, url, count)


def _browse(url: str, count: int, stop) -> None:
    import threading
    import urllib.request

    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://").rstrip("/") + "/ws"

    def one_browser() -> None:
        with connect(ws_url, origin=url.rstrip("/")) as socket:
            next_image_s = 0.0
            while not stop.is_set():
                try:
                    socket.recv(timeout=0.05)
                except TimeoutError:
                    pass
                if time.monotonic() >= next_image_s:
                    next_image_s = time.monotonic() + 0.2
                    try:
                        urllib.request.urlopen(url.rstrip("/") + "/api/camera.jpg", timeout=1.0).read()
                    except OSError:
                        pass  # no frame yet

    threads = [threading.Thread(target=one_browser, daemon=True) for _ in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()


def _foxglove_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("foxglove") is not None


class _FoxgloveClient(_ClientProcess):
    """One Foxglove client in a process of its own, as Foxglove would be: it subscribes to every
    channel the server advertises and reads all that comes, until stopped."""

    def __init__(self, url: str):
        import multiprocessing

        self._subscribed = multiprocessing.get_context("spawn").Event()
        super().__init__(_watch_foxglove, url, self._subscribed)

    def __enter__(self) -> _FoxgloveClient:
        super().__enter__()
        self._subscribed.wait(30.0)  # the trial starts with its client watching, as the dashboard's do
        return self


def _watch_foxglove(url: str, subscribed, stop) -> None:
    import json

    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from nao_lab.trial.foxglove_live import FOXGLOVE_SUBPROTOCOL

    with connect(url, subprotocols=[FOXGLOVE_SUBPROTOCOL], compression=None, max_size=None) as socket:
        while not stop.is_set():
            try:
                frame = socket.recv(timeout=0.05)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(frame, str) and json.loads(frame).get("op") == "advertise":
                channels = json.loads(frame)["channels"]
                socket.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": c["id"], "channelId": c["id"]} for c in channels]}))
                subscribed.set()


def measure_recorder(duration_s: float = 6.0) -> dict:
    """Cost of all record calls of one tick on the loop, and lateness with recording on vs off [ms]."""
    from nao_lab.log.bench import measure_recorder_cost

    with tempfile.TemporaryDirectory() as directory:
        report = measure_recorder_cost(directory, duration_s=duration_s)
    return {
        "recorder_cost_ms": report.tick_record_p50_ms,
        "recorder_cost_p99_ms": report.tick_record_p99_ms,
        "recorder_lateness_on_p99_ms": report.lateness_on_p99_ms,
        "recorder_lateness_off_p99_ms": report.lateness_off_p99_ms,
    }


def _render_keys() -> dict:
    render = measure_render_ms()
    return {"synthetic_render_ms": render["median_ms"], "synthetic_render_total_ms": render["total_median_ms"]}


def machine_description() -> str:
    """This machine's processor and core count, e.g. "Intel(R) Core(TM) i5-8250U, 8 cores"."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = " ".join(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


# ---------------------------------------------------------------------- live trials
#: How long a chromium page may take to load the dashboard and connect to it [s] (a cold start
#: on a slow laptop).
PAGE_CONNECT_TIMEOUT_S = 30.0
#: Once a page holds its connection, time for its scripts to start (the snapshot, the
#: WebSocket, the first draw) before the trial starts [s]: the page's start-up is not the load
#: a lab's open page puts on a trial, so it is neither in the trial nor in chromium's CPU share.
PAGE_SETTLE_S = 2.0
#: The keys of the trial with browser pages (None where it was not measured).
BROWSER_KEYS = (
    "browser_cpu_share",
    "frames_processed_share_browser",
    "loop_lateness_p99_ms_browser",
    "lost_ticks_browser",
    "frame_to_command_p50_ms_browser",
    "frame_to_command_p99_ms_browser",
)


@dataclass
class LiveTrial:
    """One live trial measured in-process: the runner's result, chromium's CPU when pages
    watched it (``browser``: None without pages), and what its log grew by per second of
    trial (:func:`nao_lab.log.reader.message_bytes_per_s`; None when it was not run)."""

    result: TrialResult | None
    browser: BrowserLoadReport | None = None
    log_bytes_per_s: float | None = None

    @property
    def frames_processed_share(self) -> float | None:
        captured = self.result.metrics["frames_captured"]
        return self.result.metrics["frames_processed"] / captured if captured else None


def _trial_description(loaded, parts, duration_s: float) -> dict:
    """The dashboard's description of the trial (robot, camera, the path in the image), as
    `nao-lab run-trial` sends it, so that the page draws what it draws in a lab."""
    info = parts.robot.info()
    times_s = np.linspace(0.0, duration_s, 31)
    path_world = np.column_stack([[loaded.xd.position(t) for t in times_s], np.zeros_like(times_s), np.zeros_like(times_s)])
    calibration = parts.calibration
    return messages.trial(
        info.backend,
        info.body_id,
        "synthetic",
        tuple(calibration.image_size),
        duration_s,
        parts.runner.settings.rate_hz,
        calibration.world_to_image(path_world),
        loaded.config.name,
    )


def run_live_trial(duration_s: float, pages: int = 0, seed: int = 0) -> LiveTrial:
    """A default live trial in this process, logged as `nao-lab run-trial` logs it; with
    ``pages`` > 0 also served by the dashboard and watched by that many chromium pages
    (1920x1080, :class:`BrowserPages`).

    The pages open before the trial is built (their start-up overlaps it), and the trial
    starts once they hold their connection and have settled (:data:`PAGE_SETTLE_S`);
    chromium's CPU share is measured over the trial alone. Where the pages cannot be opened
    (no chromium, or it does not connect) the trial is not run: ``result`` is None and
    ``browser.not_measured`` says why.
    """
    from nao_lab.dashboard.server import DashboardServer
    from nao_lab.log.reader import message_bytes_per_s
    from nao_lab.log.recorder import Recorder
    from nao_lab.trial.browser_load import NO_CHROMIUM, BrowserPages, find_chromium
    from nao_lab.trial.factory import build_trial

    if pages and find_chromium() is None:
        return LiveTrial(None, BrowserLoadReport(pages, None, None, None, NO_CHROMIUM))
    loaded = load_config()
    with contextlib.ExitStack() as stack:
        directory = stack.enter_context(tempfile.TemporaryDirectory())
        feed = browser = None
        if pages:
            server = stack.enter_context(DashboardServer(port=0, trials_dir=directory))
            browser = stack.enter_context(BrowserPages(server.url, pages))
            feed = server.feed
        parts = build_trial(loaded, duration_s=duration_s, realtime=True, seed=seed, dashboard=feed, stop_event=None if feed is None else feed.estop)
        stack.enter_context(parts.robot)
        stack.enter_context(parts.vision)
        log_path = Path(directory) / "bench.mcap"
        recorder = parts.runner.recorder = stack.enter_context(Recorder(log_path, metadata=parts.metadata, attachments=parts.attachments))
        if browser is not None:
            if not browser.wait_connected(PAGE_CONNECT_TIMEOUT_S):
                why = browser.report().not_measured or f"not measured: the page did not connect to the dashboard within {PAGE_CONNECT_TIMEOUT_S:.0f} s"
                return LiveTrial(None, BrowserLoadReport(pages, None, None, None, why))
            feed.publish(_trial_description(loaded, parts, duration_s))
            time.sleep(PAGE_SETTLE_S)
            browser.restart_measurement()
        result = parts.runner.run()
        recorder.close()  # the file whole, before its rate is read (a second close does nothing)
        return LiveTrial(result, None if browser is None else browser.report(), message_bytes_per_s(log_path))


def measure_browser_trial(duration_s: float = 10.0, pages: int = 1) -> dict:
    """The default live trial with its dashboard served and ``pages`` chromium pages of its live
    page open: chromium's CPU share (CPU-seconds per second, 1.0 = one core), the share of
    frames processed, the loop's lateness p99, lost ticks, frame-to-command latency [ms].

    Where chromium is missing (or would not show the page) every key is None and
    ``browser_not_measured`` says why; else that key is None.
    """
    trial = run_live_trial(duration_s, pages=pages)
    if trial.result is None or trial.browser.not_measured:
        return {**dict.fromkeys(BROWSER_KEYS), "browser_not_measured": trial.browser.not_measured}
    metrics = trial.result.metrics
    return {
        "browser_cpu_share": trial.browser.cpu_share,
        "frames_processed_share_browser": trial.frames_processed_share,
        "loop_lateness_p99_ms_browser": metrics["loop_lateness_p99_ms"],
        "lost_ticks_browser": metrics["lost_ticks"],
        "frame_to_command_p50_ms_browser": metrics["frame_to_command_p50_ms"],
        "frame_to_command_p99_ms_browser": metrics["frame_to_command_p99_ms"],
        "browser_not_measured": None,
    }


def run_bench(trial_s: float = 10.0, progress=None) -> dict:
    """Every measurement of `nao-lab bench`, one after the other (never two at once)."""
    stats: dict = {"machine": machine_description()}
    steps = (
        ("vision", lambda: measure_vision()),
        ("synthetic render", _render_keys),
        ("ik", lambda: measure_ik()),
        ("recorder", lambda: measure_recorder()),
        ("trial loop", lambda: measure_trial_loop(trial_s)),
        ("trial with a chromium page", lambda: measure_browser_trial(trial_s)),
    )
    for i, (name, measure) in enumerate(steps):
        if progress is not None:
            progress(name, i, len(steps))
        stats.update(measure())
    return stats


# ---------------------------------------------------------------------- nao-lab bench --quick
#: `--quick`: the short live trial [s] (default config, dashboard off, logged): long enough
#: for ~200 frames and ~350 ticks, short enough for the whole quick bench to take ~15 s.
QUICK_TRIAL_S = 7.0
#: `--quick`: frames rendered, and tracked by both trackers (the full bench: 120 and 40).
QUICK_RENDER_FRAMES = 60
QUICK_VISION_FRAMES = 24
#: `--quick`: length of the simulated walk whose ticks the IK is timed on [s].
QUICK_IK_WALK_S = 8.0

# Whether this machine keeps up with a live trial at the config's camera and control rates.
# Each criterion is what a trial needs, not a nicety; `--quick` names the ones that fail.
#: Render (its preparation included) + ROI-tracked detection, p95, at most this share of the
#: camera's frame period: the vision worker keeps to one core, which it shares with the log
#: writer, the dashboard server and a browser; half the period for vision leaves them the rest.
KEEP_UP_VISION_SHARE_OF_FRAME_PERIOD = 0.5
# Render (from the capture) + ROI-tracked detection, p95, at most the longest capture lead
# (the control period less the tick's reserve, nao_lab.trial.capture_lead): the lead follows
# these times, and a frame that needs more misses the tick it was captured for, its feedback
# reaching the command one control period older.
#: The frame-to-command p99 of the short trial at most this many control periods: a frame
#: that missed its tick is used one period later (1.5: the rare one only).
KEEP_UP_MAX_FRAME_TO_COMMAND_P99_PERIODS = 1.5
#: At least this share of the captured frames processed by the short trial: a frame skipped is
#: a foothold estimate one frame older (run-trial flags a share below 80 % as LOW).
KEEP_UP_MIN_FRAMES_PROCESSED_SHARE = 0.95
#: The loop's wake-up lateness p99 at most this [ms]: a tenth of the 20 ms tick, so the
#: commands leave on their grid (the servo lead assumes it) with the tick's own work to fit.
KEEP_UP_MAX_LATENESS_P99_MS = 2.0
#: Ticks without a base estimate allowed in the short trial: none (a lost tick holds the
#: command on an old estimate; a lab's trial stops after tag_lost_timeout_s of them).
KEEP_UP_MAX_LOST_TICKS = 0
#: What to try when it does not keep up.
KEEP_UP_ADVICE = "close other programs, lower trial.camera_fps"


def keep_up_verdict(stats: dict, frame_period_ms: float, tick_ms: float, capture_lead_ms: float) -> tuple[bool, list[str], str]:
    """Whether this machine keeps up (the KEEP_UP_* criteria): (keeps_up, reasons, line).

    ``reasons``: when it keeps up, every criterion it meets; else the ones it fails. ``line``:
    the verdict in one line.
    """
    vision_ms = stats["synthetic_render_total_p95_ms"] + stats["vision_tracked_p95_ms"]
    vision_budget_ms = KEEP_UP_VISION_SHARE_OF_FRAME_PERIOD * frame_period_ms
    latency_ms = stats["synthetic_render_p95_ms"] + stats["vision_tracked_p95_ms"]
    share = stats["frames_processed_share"]
    lateness_ms = stats["loop_lateness_p99_ms"]
    lost = stats["lost_ticks"]
    abort = stats["abort_reason"]
    f2c_ms = stats.get("frame_to_command_p99_ms")
    f2c_budget_ms = KEEP_UP_MAX_FRAME_TO_COMMAND_P99_PERIODS * tick_ms
    checks = [
        (
            vision_ms <= vision_budget_ms,
            f"render+detect p95 {vision_ms:.1f} ms {'<=' if vision_ms <= vision_budget_ms else '>'} {vision_budget_ms:.1f} ms "
            f"({100 * KEEP_UP_VISION_SHARE_OF_FRAME_PERIOD:.0f} % of the {frame_period_ms:.1f} ms frame period)",
        ),
        (
            latency_ms <= capture_lead_ms,
            f"capture to detection p95 {latency_ms:.1f} ms {'<=' if latency_ms <= capture_lead_ms else '>'} the longest capture lead, {capture_lead_ms:.1f} ms",
        ),
        (
            share is not None and share >= KEEP_UP_MIN_FRAMES_PROCESSED_SHARE,
            "no frames captured"
            if share is None
            else f"frames {100 * share:.0f} % processed {'>=' if share >= KEEP_UP_MIN_FRAMES_PROCESSED_SHARE else '<'} "
            f"{100 * KEEP_UP_MIN_FRAMES_PROCESSED_SHARE:.0f} %",
        ),
        (
            lateness_ms is not None and lateness_ms <= KEEP_UP_MAX_LATENESS_P99_MS,
            "no ticks ran"
            if lateness_ms is None
            else f"loop lateness p99 {lateness_ms:.2f} ms {'<=' if lateness_ms <= KEEP_UP_MAX_LATENESS_P99_MS else '>'} "
            f"{KEEP_UP_MAX_LATENESS_P99_MS:.0f} ms of the {tick_ms:.0f} ms tick",
        ),
        (
            f2c_ms is not None and f2c_ms <= f2c_budget_ms,
            "no frame reached a command"
            if f2c_ms is None
            else f"frame to command p99 {f2c_ms:.1f} ms {'<=' if f2c_ms <= f2c_budget_ms else '>'} {f2c_budget_ms:.0f} ms",
        ),
        (lost <= KEEP_UP_MAX_LOST_TICKS, f"{lost} lost ticks" + (" (none allowed)" if lost > KEEP_UP_MAX_LOST_TICKS else "")),
        (abort is None, "the trial ran to its end" if abort is None else f"the trial aborted ({abort})"),
    ]
    failed = [text for ok, text in checks if not ok]
    if failed:
        return False, failed, f"this machine does NOT keep up: {'; '.join(failed)} ({KEEP_UP_ADVICE})"
    line = (
        f"this machine keeps up: render+detect {vision_ms:.1f} ms of the {frame_period_ms:.0f} ms frame period, "
        f"loop lateness p99 {lateness_ms:.1f} ms of the {tick_ms:.0f} ms tick; frames {100 * share:.0f} % processed"
    )
    return True, [text for _ok, text in checks], line


def run_quick_bench(trial_s: float = QUICK_TRIAL_S, progress=None) -> dict:
    """`nao-lab bench --quick`: render, ROI-tracked and full-frame detection, the IK's p99 and a
    short live trial (default config, dashboard off), then whether this machine keeps up
    (:func:`keep_up_verdict`): ``keeps_up``, ``keeps_up_reasons``, ``verdict``."""
    from nao_lab.vision.calibration import default_calibration

    stats: dict = {"machine": machine_description()}

    def render() -> dict:
        r = measure_render_ms(frames=QUICK_RENDER_FRAMES)
        return {
            "synthetic_render_ms": r["median_ms"],
            "synthetic_render_p95_ms": r["p95_ms"],
            "synthetic_render_total_ms": r["total_median_ms"],
            "synthetic_render_total_p95_ms": r["total_p95_ms"],
        }

    def vision() -> dict:
        c = compare_foot_tracking(QUICK_VISION_FRAMES, seed=1, calibration=default_calibration())
        return {
            "vision_tracked_ms": c["roi"]["median_ms"],
            "vision_tracked_p95_ms": c["roi"]["p95_ms"],
            "vision_full_frame_ms": c["full"]["median_ms"],
            "vision_full_frame_p95_ms": c["full"]["p95_ms"],
        }

    def ik() -> dict:
        r = measure_ik(QUICK_IK_WALK_S)
        return {"ik_p50_ms": r["ik_p50_ms"], "ik_p99_ms": r["ik_p99_ms"]}

    def trial() -> dict:
        live = run_live_trial(trial_s)
        m = live.result.metrics
        return {
            "trial_duration_s": trial_s,
            "frames_processed_share": live.frames_processed_share,
            "lost_ticks": m["lost_ticks"],
            "loop_lateness_p99_ms": m["loop_lateness_p99_ms"],
            "overruns": m["overruns"],
            "frame_to_command_p50_ms": m["frame_to_command_p50_ms"],
            "frame_to_command_p99_ms": m["frame_to_command_p99_ms"],
            "abort_reason": m["abort_reason"],
            # the short trial's log per second of trial: a default 30 s trial's is about 10 %
            # more (1.32 against 1.19 MB/s, simulated time), as the start and the safe stop,
            # which log less, weigh less in its longer span
            "log_bytes_per_s": live.log_bytes_per_s,
        }

    steps = (("synthetic render", render), ("vision", vision), ("ik", ik), ("short live trial", trial))
    for i, (name, measure) in enumerate(steps):
        if progress is not None:
            progress(name, i, len(steps))
        stats.update(measure())
    cfg = load_config().config
    longest_lead_ms = 1e3 * CaptureLead(cfg.trial.capture_lead_s, 1.0 / cfg.controller.rate_hz).max_s
    keeps_up, reasons, line = keep_up_verdict(
        stats, frame_period_ms=1e3 / cfg.trial.camera_fps, tick_ms=1e3 / cfg.controller.rate_hz, capture_lead_ms=longest_lead_ms
    )
    stats.update(keeps_up=keeps_up, keeps_up_reasons=reasons, verdict=line)
    return stats
