"""Build a trial's parts from a config and the command-line choices.

The one place that maps names ("kinematic", "mujoco", "naoqi", "synthetic", a device) to classes;
nothing else branches on them (STYLE: a small hardware seam, injected).
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import yaml

from nao_lab import __version__
from nao_lab.clock import MonotonicClock, SimClock
from nao_lab.config import LoadedConfig
from nao_lab.control.position_controller import PositionController, start_posture
from nao_lab.errors import CalibrationError, CameraError, ConfigError
from nao_lab.estimation.base_estimator import BaseEstimator, PlanarPose
from nao_lab.math.rotations import planar_pose
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params
from nao_lab.priorities import PriorityPlan, plan_priorities
from nao_lab.robot.robot import Robot
from nao_lab.trial.checklist import ChecklistContext
from nao_lab.trial.mock_robot import kinematic_mock_at_start
from nao_lab.trial.runner import TrialRunner
from nao_lab.trial.runner_settings import RunnerSettings
from nao_lab.trial.safety import RENDERED_BODY_VIEW_HINT, VIEW_HINT, SafetyEnvelope, SafetyLimits
from nao_lab.vision.calibration import (
    DEFAULT_CALIBRATION_RESOURCE,
    DEFAULT_MAX_RMS_MM,
    RENDERED_BODY_CALIBRATION_RESOURCE,
    FloorCalibration,
    calibration_layout,
    default_calibration,
    load_calibration,
)
from nao_lab.vision.camera_check import CameraMovedWatch
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.feet import DEFAULT_FEET_RESOURCE, TOE_PLATE_FEET_RESOURCE, default_feet, load_feet
from nao_lab.vision.layout import load_layout
from nao_lab.vision.mujoco_camera import RENDERED
from nao_lab.vision.pipeline import InlineVision, ProcessVision, VisionPipeline, VisionSpec, trial_camera_check, trial_tracker
from nao_lab.vision.resources import read_config_text
from nao_lab.vision.sources import SYNTHETIC, check_camera_source, is_device
from nao_lab.world import GroundTruth

ROBOTS = ("kinematic", "mujoco", "naoqi")


@dataclass
class TrialParts:
    """Everything a trial needs, built but not yet started."""

    runner: TrialRunner
    robot: Robot
    vision: VisionPipeline
    ground_truth: GroundTruth
    metadata: dict[str, dict[str, str]]
    attachments: list[tuple[str, str, bytes]]
    calibration: FloorCalibration | None = None


def git_commit() -> str:
    """The commit of the source tree nao-lab runs from.

    From git when the package runs from its own checkout (an editable install: the checkout's
    top level holds this package); else the commit recorded when the package was built
    (``pip install .`` from a checkout writes ``nao_lab/_build_info.json``); "unknown" when
    neither exists (e.g. built from an archive without git). An installed package never asks
    git: site-packages may lie inside some other repository.
    """
    source_root = Path(__file__).resolve().parents[2]
    try:
        result = subprocess.run(["git", "rev-parse", "--show-toplevel", "HEAD"], cwd=source_root, capture_output=True, text=True, timeout=5)
        lines = result.stdout.split()
        if result.returncode == 0 and len(lines) == 2 and Path(lines[0]).resolve() == source_root:
            return lines[1]
    except (OSError, subprocess.SubprocessError):
        pass
    return build_info().get("git_commit", "unknown")


def build_info() -> dict[str, str]:
    """What was recorded when the package was built (empty when nothing was)."""
    from importlib import resources

    try:
        return json.loads(resources.files("nao_lab").joinpath("_build_info.json").read_text())
    except (OSError, ValueError):
        return {}


def software_versions() -> dict[str, str]:
    """Versions of nao-lab and the components that shape its numbers."""
    from importlib import metadata

    versions = {"nao-lab": __version__, "python": platform.python_version()}
    for package in ("pin", "numpy", "opencv-python-headless", "pupil-apriltags", "mcap", "scipy"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    return versions


def build_trial(
    loaded: LoadedConfig,
    robot_name: str = "kinematic",
    camera_source: str = "synthetic",
    calibration_path: str | None = None,
    layout_path: str | None = None,
    duration_s: float | None = None,
    open_loop: bool = False,
    seed: int | None = None,
    realtime: bool | None = None,
    naoqi_url: str | None = None,
    rate_hz: float | None = None,
    stop_event=None,
    on_tick=None,
    dashboard=None,
    live_view: bool = False,
    camera_fps: float | None = None,
    camera_stamps: str = "auto",
    video_path: str | None = None,
) -> TrialParts:
    """Build the parts of a trial (without the recorder, which the caller owns).

    ``layout_path``: the marker layout the calibration was made from (default: the config's,
    else the one the calibration carries, else the shipped one when it was made from it).
    ``live_view``: the camera's frames are also encoded for a dashboard at
    ``trial.live_view_fps`` (as they are when ``dashboard`` is given). ``camera_fps``: the
    camera's frame rate [Hz] in place of ``trial.camera_fps``. ``camera_stamps``: how an image
    folder's frames are stamped ("auto", "names" or "fps", see
    :class:`~nao_lab.vision.file_camera.ImageFolderCamera`). ``video_path``: every camera frame
    is also written to this video, as the tracker saw it (see
    :mod:`nao_lab.vision.video_recorder`)."""
    cfg = loaded.config
    trial = cfg.trial
    if robot_name not in ROBOTS:
        raise ConfigError(f"unknown robot '{robot_name}'; choose one of {', '.join(ROBOTS)}", field="--robot")
    if camera_fps is not None:
        if not (math.isfinite(camera_fps) and camera_fps > 0):
            raise ConfigError(f"--fps must be a positive frame rate [Hz], got {camera_fps}")
        trial = trial.model_copy(update={"camera_fps": float(camera_fps)})
    seed = trial.seed if seed is None else seed
    duration_s = trial.duration_s if duration_s is None else duration_s
    realtime = not trial.simulated_time if realtime is None else realtime
    # who gets the CPU (probed once, here: the vision worker starts below with it)
    priorities = plan_priorities(trial.realtime) if realtime else PriorityPlan()
    rate_hz = cfg.controller.rate_hz if rate_hz is None else rate_hz
    gait = loaded.gait
    clock = MonotonicClock() if realtime else SimClock()
    calibration_file = calibration_path or (str(loaded.resolve(cfg.vision.calibration)) if cfg.vision.calibration else None)
    rendered = camera_source == RENDERED
    # where the rendered body is drawn, the shipped lab is one whose camera sees the feet past it
    body_in_view = rendered and cfg.camera.rendered_body
    shipped_calibration = RENDERED_BODY_CALIBRATION_RESOURCE if body_in_view else DEFAULT_CALIBRATION_RESOURCE
    calibration = load_calibration(calibration_file) if calibration_file else default_calibration(shipped_calibration)
    if rendered:  # before the robot is made: MuJoCo picks its OpenGL backend when first imported
        gl_backend = _check_rendered_camera(robot_name, calibration)
    else:
        _check_camera(camera_source, realtime, trial.camera_fps, calibration, camera_stamps)  # before anything moves
    # the markers the calibration was made from: the checklist looks for them, the overlays
    # draw them, the log attaches them (and the synthetic camera shows them)
    layout_file = layout_path or loaded.resolve(cfg.vision.layout)
    given_layout = load_layout(layout_file) if layout_file else None
    layout = calibration_layout(calibration, calibration_file or shipped_calibration, given_layout)
    feet_file = loaded.resolve(cfg.vision.feet)
    feet = load_feet(feet_file) if feet_file else default_feet(TOE_PLATE_FEET_RESOURCE if body_in_view else DEFAULT_FEET_RESOURCE)
    feet.check_apart_from_markers(layout)

    feedback = build_feedback(loaded, open_loop, rate_hz, clock.now_ns())
    planner_model = feedback.controller.model
    if robot_name == "kinematic":
        robot: Robot = kinematic_mock_at_start(loaded, clock, seed)
    elif robot_name == "mujoco":
        from nao_lab.trial.physics_robot import physics_robot

        # the physics NAO starts where a trial puts a real one: the start posture, by the nominal model
        joints0, stance_pose0 = start_posture(planner_model, loaded.gait, loaded.xd, cfg.initial_error_m, loaded.gait.stance)
        robot = physics_robot(loaded, clock, seed, joints0, loaded.gait.stance, stance_pose0, duration_s=duration_s)
    else:
        from nao_lab.naoqi.backend import make_naoqi_robot

        robot = make_naoqi_robot(
            naoqi_url or cfg.naoqi.url,
            clock=clock,
            robot_version=cfg.robot.version,
            command_mode=cfg.naoqi.mode,
            fraction_max_speed=cfg.naoqi.fraction_max_speed,
            call_deadline_s=cfg.naoqi.call_deadline_s,
            max_missed_deadlines=cfg.naoqi.max_missed_deadlines,
            posture_speed=cfg.naoqi.posture_speed,
            min_battery_percent=cfg.naoqi.min_battery_percent,
        )
    # the optional ground truth: the simulated robots are their own world; the emulator's is a
    # service of the connected session; a real NAO has none
    world = GroundTruth(lambda: robot) if robot_name in ("kinematic", "mujoco") else GroundTruth(lambda: robot.emulator_world())

    effects = loaded.synthetic_effects()  # the webcam's faults (camera.effects), seeded by the trial's seed
    camera_metadata = {"source": camera_source, "effects": json.dumps(asdict(effects), default=str, sort_keys=True)}
    rendered_camera = rendered_spec = None
    if rendered:
        rendered_spec = _rendered_camera_spec(loaded, calibration, gl_backend, cfg.camera.rendered_body)
        rendered_camera = rendered_spec.build(layout, feet, effects, seed)
        camera_metadata.update(rendered_camera.settings.to_metadata())
        if realtime:  # the vision process renders its own; this one says whether the machine keeps up
            try:
                _check_rendered_rate(rendered_camera, trial.camera_fps)
            finally:
                rendered_camera.close()
            rendered_camera = None
    preview_rate_hz = trial.live_view_fps if live_view or dashboard is not None else 0.0
    vision = _build_vision(
        camera_source,
        calibration,
        feet,
        layout,
        cfg.vision.method,
        seed,
        trial,
        world,
        clock,
        preview_rate_hz,
        priorities,
        camera_stamps,
        video_path,
        checks=cfg.vision,
        effects=effects,
        rendered_camera=rendered_camera,
        rendered_spec=rendered_spec,
    )

    controller, estimator = feedback.controller, feedback.estimator
    limits = SafetyLimits(
        # the open-loop baseline is meant to fall behind x_d: its drift is the measurement
        max_abs_x_error_m=math.inf if open_loop else trial.max_abs_x_error_m,
        tag_lost_timeout_s=trial.tag_lost_timeout_s,
        max_consecutive_ik_failures=trial.max_consecutive_ik_failures,
        min_base_height_m=trial.min_base_height_m,
        max_base_tilt_rad=math.radians(trial.max_base_tilt_deg),
        joint_limit_margin_rad=math.radians(trial.joint_limit_margin_deg),
    )
    safety = SafetyEnvelope(
        limits, planner_model.joint_names, planner_model.lower_rad, planner_model.upper_rad, RENDERED_BODY_VIEW_HINT if body_in_view else VIEW_HINT
    )
    settings = RunnerSettings(
        duration_s=duration_s,
        rate_hz=rate_hz,
        capture_lead_s=trial.capture_lead_s,
        settle_s=trial.settle_s,
        nominal_foot_y_m={side: gait.nominal_foot_y_m(side) for side in ("left", "right")},
        transition_speed_fraction=cfg.naoqi.transition_speed_fraction,
        # over NAOqi: the sensors are requested ahead of each tick, and a step ends on the feet's FSR
        robot_read_lead_s=cfg.naoqi.read_lead_s if robot_name == "naoqi" else 0.0,
        fsr_landing=robot_name == "naoqi",
        fsr_contact_kg=cfg.naoqi.fsr_contact_kg,
        fsr_release_kg=cfg.naoqi.fsr_release_kg,
        fsr_min_total_kg=cfg.naoqi.fsr_min_total_kg,
        # a robot whose FSR measure the soles' contact: a landing counts once the weight moved
        landing_needs_weight_shift=trial.landing_needs_weight_shift and robot.capabilities.foot_contact,
        max_unmoved_landing_s=trial.max_unmoved_landing_s,
        max_reading_age_s=cfg.naoqi.max_reading_age_s,
        max_stale_ticks=cfg.naoqi.max_missed_deadlines,
        max_step_gap_s=loaded.max_step_gap_s(duration_s),
        disk_reserve_s=trial.disk_reserve_s,
        min_frame_share=trial.min_frame_share,
        frame_check_s=trial.frame_check_s,
        max_lost_tick_share=trial.max_lost_tick_share,
        priorities=priorities,
    )
    markers_px = [(m.tag_id, calibration.world_to_image(m.corners_in_world())) for m in layout.all_markers]
    checklist = ChecklistContext(
        calibration,
        calibration_file or "shipped default",
        camera_source in (SYNTHETIC, RENDERED),  # both show the shipped calibration's own camera
        # the markers it was fitted to (a calibration that records none: the layout's fit markers)
        list(calibration.markers_used) or [m.tag_id for m in layout.markers],
        {f.side: f.tag_id for f in feet.feet},
        DEFAULT_MAX_RMS_MM,
    )
    runner = TrialRunner(
        clock,
        vision,
        robot,
        estimator,
        controller,
        safety,
        settings,
        ground_truth=world,
        stop_event=stop_event,
        on_tick=on_tick,
        dashboard=dashboard,
        project_px=calibration.world_to_image,
        marker_corners_px=markers_px,
        checklist_context=checklist,
        min_battery_percent=cfg.naoqi.min_battery_percent,
        camera_watch=CameraMovedWatch(cfg.vision.camera_moved_warn_px, cfg.vision.camera_moved_abort_mm) if cfg.vision.camera_check_hz > 0 else None,
    )

    resolved = cfg.model_dump(mode="json")
    resolved["_run"] = {
        "robot": robot_name,
        "camera": camera_source,
        "duration_s": duration_s,
        "open_loop": open_loop,
        "seed": seed,
        "realtime": realtime,
        "rate_hz": rate_hz,
        "camera_fps": trial.camera_fps,
        "camera_stamps": camera_stamps,
        "fsr_landing": settings.fsr_landing,
        "landing_needs_weight_shift": settings.landing_needs_weight_shift,
        "naoqi_url": (naoqi_url or cfg.naoqi.url) if robot_name == "naoqi" else None,
    }
    metadata = {
        "config": {"resolved_json": json.dumps(resolved, sort_keys=True), "path": str(loaded.path), "name": cfg.name},
        "gait": {"name": gait.name, "sha256": gait.digest(), "path": str(gait.source), "order": str(gait.order), "step_length_m": repr(gait.step_length_m)},
        "gains": {
            "controller": json.dumps(cfg.controller.model_dump(), sort_keys=True),
            "open_loop": str(open_loop),
            "safety": json.dumps({k: v if math.isfinite(v) else None for k, v in limits.__dict__.items()}, sort_keys=True),
        },
        "calibration": {
            "source": calibration_file or "shipped default",
            "resource": calibration_file or shipped_calibration,
            "summary": json.dumps(_calibration_summary(calibration), default=str),
            "layout": layout.source,
        },
        "software": dict(software_versions(), git_commit=git_commit()),
        "priorities": dict(priorities.as_metadata(), vision_got=vision.priority),
        "camera": camera_metadata,
    }
    attachments = [("config.yaml", "application/yaml", Path(loaded.path).read_bytes())]
    if gait.source is not None:
        attachments.append(("gait.yaml", "application/yaml", Path(gait.source).read_bytes()))
    calibration_bytes = Path(calibration_file).read_bytes() if calibration_file else read_config_text(shipped_calibration).encode()
    attachments.append(("calibration.yaml", "application/yaml", calibration_bytes))
    # the foot tags and the floor markers as used: a replay recomputes the soles from the
    # logged corners with them (under another calibration, say)
    attachments.append(("feet.yaml", "application/yaml", yaml.safe_dump(feet.to_dict(), sort_keys=False).encode()))
    attachments.append(("layout.yaml", "application/yaml", yaml.safe_dump(layout.to_dict(), sort_keys=False).encode()))
    return TrialParts(runner, robot, vision, world, metadata, attachments, calibration)


@dataclass(frozen=True)
class Feedback:
    """The closed loop's two parts, built from a config: the trial's, and a replay's re-run.

    Attributes:
        controller: The IK-adapted position controller, at the trial's start posture.
        estimator: The base estimator, seeded with the start pose of the stance sole.
    """

    controller: PositionController
    estimator: BaseEstimator


def build_feedback(loaded: LoadedConfig, open_loop: bool, rate_hz: float, start_ns: int) -> Feedback:
    """The controller and estimator of a trial from its config, at its start posture.

    Args:
        loaded: The config (its gait, x_d(t), gains, robot version, initial error).
        open_loop: The open-loop baseline.
        rate_hz: The control rate [Hz].
        start_ns: When the estimator starts counting its vision age [ns].
    """
    cfg = loaded.config
    params = robot_params(cfg.robot.version)
    gait = loaded.gait
    controller_config = loaded.controller_config(open_loop)
    if rate_hz != controller_config.rate_hz:
        controller_config = replace(controller_config, rate_hz=rate_hz)
    planner_model = NaoModel(params)
    joints0, stance_pose0 = start_posture(planner_model, gait, loaded.xd, cfg.initial_error_m, gait.stance)
    controller = PositionController(planner_model, gait, loaded.xd, controller_config, gait.stance, stance_pose0, joints0)
    estimator = BaseEstimator(
        NaoModel(params),
        gait.stance,
        PlanarPose(*planar_pose(stance_pose0)),
        hold_s=cfg.trial.tag_hold_s,
        start_ns=start_ns,
        tilt_deadband_rad=loaded.tip_deadband_rad,
        landing_offset_steps=cfg.trial.landing_offset_steps,
        landing_settle_s=cfg.trial.landing_settle_s,
    )
    return Feedback(controller, estimator)


def _check_rendered_camera(robot_name: str, calibration: FloorCalibration) -> str:
    """Refuse ``--camera mujoco`` where it cannot run, in one line; the GL backend it renders with."""
    if robot_name not in ("mujoco", "naoqi"):
        raise ConfigError(
            "--camera mujoco renders the physics NAO's scene: give --robot mujoco (or --robot naoqi with fake-naoqi --world mujoco)", field="--camera"
        )
    if not calibration.has_pose:
        raise CalibrationError(
            "--camera mujoco renders at the calibration's camera pose: this calibration is a homography only; give one with intrinsics and a pose"
        )
    from nao_lab.vision.mujoco_camera import choose_gl_backend

    return choose_gl_backend()


#: The share of a live trial's frame period the rendered camera may take: the rest is the
#: frame's detection and the machine's other work.
RENDER_SHARE_OF_FRAME = 0.6


def _check_rendered_rate(camera, fps: float) -> None:
    """Refuse a live rendered camera this machine cannot render at ``fps``, saying what it can."""
    from nao_lab.vision.mujoco_camera import frame_render_s

    render_s = frame_render_s(camera)
    max_fps = RENDER_SHARE_OF_FRAME / render_s
    if fps > max_fps:
        raise ConfigError(
            f"--camera mujoco renders a 1080p frame in {render_s * 1e3:.0f} ms on this machine, too slow for {fps:g} fps in real time: "
            f"run it in simulated time (--fast, with --robot mujoco), or give --fps {math.floor(max_fps * 10) / 10:g} or lower",
            field="--camera",
        )


def _rendered_camera_spec(loaded: LoadedConfig, calibration: FloorCalibration, gl_backend: str, show_body: bool):
    """How the webcam rendered by MuJoCo is built: the physics robot's model from the config
    (the one the physics robot, or the emulator, is made from: the render needs its shapes and
    its qpos layout, which the seeded mass draws leave alone), at the calibration's intrinsics
    and pose."""
    from nao_lab.model.mjcf import mjcf_from_params
    from nao_lab.trial.physics_robot import mjcf_options
    from nao_lab.vision.mujoco_camera import RenderedCameraSpec

    params = robot_params(loaded.config.robot.version)
    return RenderedCameraSpec(mjcf_from_params(params, mjcf_options(loaded)), params, calibration, gl_backend, show_body)


def _check_camera(source: str, realtime: bool, fps: float, calibration, folder_stamps: str = "auto") -> None:
    """Refuse a bad ``--camera`` up front, with one line that names it."""
    if source == SYNTHETIC:
        return
    if not realtime and is_device(source):
        raise ConfigError("a live camera cannot run in simulated time: drop --fast, or give a recording (a video file or an image folder)", field="--camera")
    try:
        size = check_camera_source(source, fps=fps, folder_stamps=folder_stamps)
        calibration.check_image_size(size)
    except (CameraError, CalibrationError) as error:
        raise CameraError(f"--camera {source}: {error}") from None


def _build_vision(
    source,
    calibration,
    feet,
    layout,
    method,
    seed,
    trial,
    world,
    clock,
    preview_rate_hz: float,
    priorities: PriorityPlan,
    folder_stamps: str = "auto",
    video_path: str | None = None,
    effects=None,
    checks=None,
    rendered_camera=None,
    rendered_spec=None,
) -> VisionPipeline:
    """Live trials see through a worker process; simulated time sees inline, deterministically.
    ``checks``: the config's vision section (its camera check; None: no check)."""
    check_hz = checks.camera_check_hz if checks is not None else 0.0
    warn_px = checks.camera_moved_warn_px if checks is not None else math.inf
    recalibrate_mm = checks.camera_moved_abort_mm if checks is not None and checks.recalibrate_live else None
    if clock.realtime:
        spec = VisionSpec(
            source,
            calibration,
            feet,
            method,
            seed,
            trial.camera_fps,
            trial.jpeg_quality,
            trial.image_log_rate_hz,
            layout,
            clock,
            preview_rate_hz,
            priorities,
            folder_stamps=folder_stamps,
            device_latency_s=trial.camera_latency_s,  # a device's frames are stamped when they were exposed, not grabbed
            video_path=video_path,
            synthetic_effects=effects,
            camera_check_hz=check_hz,
            camera_moved_warn_px=warn_px,
            camera_recalibrate_mm=recalibrate_mm,
            rendered=rendered_spec,
        )
        return ProcessVision(spec)
    if rendered_camera is not None:
        camera = rendered_camera
        fps = trial.camera_fps
    elif source == SYNTHETIC:
        from nao_lab.vision.synthetic_camera import SyntheticCamera

        camera = SyntheticCamera(world, feet=feet, layout=layout, seed=seed, effects=effects)
        fps = trial.camera_fps
    else:
        from nao_lab.vision.sources import open_camera

        camera = open_camera(source, fps=trial.camera_fps, folder_stamps=folder_stamps)  # stamped by the loop's capture instants
        fps = float(getattr(camera, "fps", trial.camera_fps))
    tracker = trial_tracker(calibration, feet, method)
    check = None
    if check_hz > 0:  # a detector of its own: the check runs beside the next frames where it can
        check = trial_camera_check(calibration, layout, TagDetector(quad_decimate=2.0), check_hz, warn_px, recalibrate_mm)
    return InlineVision(camera, tracker, trial.jpeg_quality, trial.image_log_rate_hz, fps, preview_rate_hz, video_path, check)


def _calibration_summary(calibration) -> dict:
    summary = {}
    for key in ("image_size", "rms_mm", "max_mm", "check_rms_mm", "layout_sha256", "created", "has_pose"):
        summary[key] = getattr(calibration, key)
    return summary
