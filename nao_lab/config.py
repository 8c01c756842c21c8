"""Typed configuration: the YAML files under configs/ and the one place for precedence.

Precedence: command-line flags > the config file > the shipped defaults. A config names only
what differs: every field it leaves out takes the shipped default (the gait, the feet, the
calibration, the marker layout among them). A relative path the user writes is relative to
the user's file; the shipped defaults resolve inside the installed package. Every error names
the file and the field, and an unknown field names the closest valid one.
"""

from __future__ import annotations

import difflib
import logging
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from nao_lab.control.position_controller import ControllerConfig
from nao_lab.errors import ConfigError
from nao_lab.gait.gait import Gait, load_gait
from nao_lab.gait.trajectory import LinearXd, PiecewiseLinearXd, VaryingSpeedXd, XdProfile, check_c1
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.model.mjcf import MjcfOptions, ServoSettings
from nao_lab.model.params import AMBIENT_TEMPERATURE_C
from nao_lab.robot.mock_disturbances import MockDisturbances
from nao_lab.vision.pipeline import LOG_JPEG_QUALITY
from nao_lab.vision.synthetic_camera import SyntheticEffects
from nao_lab.vision.webcam_effects import (
    MAX_SUBFRAME_SAMPLES,
    AutoExposure,
    FrameFaults,
    Mjpeg,
    MotionBlur,
    PoseChange,
    RollingShutter,
    SensorNoise,
    WebcamEffects,
)
from nao_lab.yaml_io import read_yaml


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotSection(_Strict):
    """Which NAO."""

    version: Literal["V6", "V5"] = "V6"


class LinearTrajectory(_Strict):
    """x_d(t) = offset + speed t (the paper: 0.04 t - 0.01)."""

    kind: Literal["linear"] = "linear"
    speed_m_s: float = Field(0.04, gt=0.0, le=0.1)
    offset_m: float = -0.01


class PiecewiseLinearTrajectory(_Strict):
    """Straight segments through waypoints [[t_s, x_m], ...], blended to be C1."""

    kind: Literal["piecewise_linear"]
    waypoints: list[tuple[float, float]]
    blend_s: float = 0.5


class VaryingSpeedTrajectory(_Strict):
    """x_d(t) = offset + speed t + amplitude sin(2 pi t / period)."""

    kind: Literal["varying_speed"]
    speed_m_s: float = Field(0.04, gt=0.0, le=0.1)
    offset_m: float = -0.01
    amplitude_m: float = 0.02
    period_s: float = Field(10.0, gt=0.0)


Trajectory = Annotated[LinearTrajectory | PiecewiseLinearTrajectory | VaryingSpeedTrajectory, Field(discriminator="kind")]


# The defaults live with the classes that use them (ControllerConfig, MockDisturbances); the
# sections below add only the bounds a file's values must respect.
_C = ControllerConfig
_D = MockDisturbances
_M = MjcfOptions
_S = ServoSettings


class ControllerSection(_Strict):
    """The IK-adapted controller (see ControllerConfig for meanings)."""

    rate_hz: float = Field(_C.rate_hz, gt=0.0, le=1000.0)
    startup_band_m: float = Field(_C.startup_band_m, ge=0.0)
    switch_min_phase: float = Field(_C.switch_min_phase, gt=0.0, le=1.0)
    contact_height_m: float = Field(_C.contact_height_m, gt=0.0)
    loaded_contact_height_m: float = Field(_C.loaded_contact_height_m, gt=0.0, le=0.05)
    lift_height_m: float = Field(_C.lift_height_m, gt=0.0)
    theta_rate_factor: float | None = Field(_C.theta_rate_factor, gt=0.0)
    swing_blend_phase: float = Field(_C.swing_blend_phase, ge=0.0, le=1.0)
    ik_tolerance: float = Field(_C.ik_tolerance, gt=0.0)
    ik_max_iterations: int = Field(_C.ik_max_iterations, ge=1)
    ik_failure_residual: float = Field(_C.ik_failure_residual, gt=0.0)
    servo_lead_s: float = Field(_C.servo_lead_s, ge=0.0, le=0.2)
    restart_phase: bool = _C.restart_phase


class MockSection(_Strict):
    """The kinematic mock robot: how it departs from the nominal NAO, and its seeded
    disturbances (see MockDisturbances for meanings)."""

    ideal: bool = _D.ideal
    link_scale_range: float = Field(_D.link_scale_range, ge=0.0, le=0.2)
    encoder_offset_sigma_deg: float = Field(math.degrees(_D.encoder_offset_sigma_rad), ge=0.0, le=5.0)
    servo_time_constant_s: float = Field(_D.servo_time_constant_s, gt=0.0, le=1.0)
    servo_time_constant_min_s: float = Field(_D.servo_time_constant_range_s[0], gt=0.0, le=1.0)
    servo_time_constant_max_s: float = Field(_D.servo_time_constant_range_s[1], gt=0.0, le=1.0)
    step_shortfall: float = Field(_D.step_shortfall, ge=0.0, lt=1.0)
    step_shortfall_sigma: float = Field(_D.step_shortfall_sigma, ge=0.0, le=0.5)
    landing_slip_sigma_m: float = Field(_D.landing_slip_sigma_m, ge=0.0)
    landing_slip_yaw_sigma_deg: float = Field(math.degrees(_D.landing_slip_yaw_sigma_rad), ge=0.0)
    touchdown_s: float = Field(_D.touchdown_s, ge=0.0, le=1.0)
    encoder_noise_sigma_deg: float = Field(math.degrees(_D.encoder_noise_sigma_rad), ge=0.0)

    @model_validator(mode="after")
    def _servo_range_is_ordered(self) -> MockSection:
        if self.servo_time_constant_min_s > self.servo_time_constant_max_s:
            raise ValueError(
                f"servo_time_constant_min_s ({self.servo_time_constant_min_s}) exceeds servo_time_constant_max_s ({self.servo_time_constant_max_s})"
            )
        return self


class SimulateSection(_Strict):
    """`nao-lab simulate`: the base estimate is the truth plus this noise, until vision."""

    duration_s: float = Field(30.0, gt=0.0)
    seed: int = 0
    foot_estimate_sigma_m: float = Field(0.001, ge=0.0)
    foot_estimate_yaw_sigma_deg: float = Field(0.3, ge=0.0)


class TrialSection(_Strict):
    """`nao-lab run-trial`: timing, logging and the safety envelope."""

    duration_s: float = Field(30.0, gt=0.0)
    seed: int = 0
    # who gets the CPU in a live trial (nao_lab.priorities): auto, real-time scheduling or a
    # negative nice where allowed; off, the ordinary priority (YAML's on/off are booleans)
    realtime: Literal["auto", "off"] = "auto"
    # pace by simulated time, as fast as the machine goes (run-trial --fast)
    simulated_time: bool = False
    camera_fps: float = Field(30.0, gt=0.0, le=240.0)
    # a device's exposure-to-host latency, subtracted from each frame's grab stamp [s] (null:
    # one frame period, see nao_lab.vision.device_camera.default_latency_s)
    camera_latency_s: float | None = Field(None, ge=0.0, le=0.5)
    # where a live trial's capture lead starts; it then follows the measured render+detect time
    capture_lead_s: float = Field(0.011, gt=0.0, le=0.1)
    # a trial that processes less than this share of its frames, or loses its estimate on more
    # than this share of its ticks, runs degraded and says so
    min_frame_share: float = Field(0.9, ge=0.0, le=1.0)
    max_lost_tick_share: float = Field(0.01, ge=0.0, le=1.0)
    # the window over which the share of frames processed is judged [s]
    frame_check_s: float = Field(5.0, gt=0.0, le=60.0)
    image_log_rate_hz: float = Field(5.0, ge=0.0)
    # the dashboard's live camera: its own rate, above the log's (a logged frame serves both)
    live_view_fps: float = Field(10.0, ge=0.0, le=30.0)
    jpeg_quality: int = Field(LOG_JPEG_QUALITY, ge=10, le=100)
    tag_hold_s: float = Field(0.2, ge=0.0)
    # a landing foot's pose until the camera sees it: the kinematics plus the side's mean
    # offset (first sighting less kinematics) over this many landings (0: the kinematics alone)
    landing_offset_steps: int = Field(16, ge=0, le=1000)
    # frames captured this soon after a judged landing show the foot still in the air [s]
    landing_settle_s: float = Field(0.02, ge=0.0, le=0.5)
    # the inertial unit's torso tilt beyond the kinematics' that tips the stance sole in the
    # base estimate (null, the default: the sole is taken flat; a bias of the unit's beyond
    # the band is taken for a tip, so it is for a unit known to within it)
    tip_deadband_deg: float | None = Field(None, ge=0.0, le=20.0)
    tag_lost_timeout_s: float = Field(2.0, gt=0.0)
    max_abs_x_error_m: float = Field(0.10, gt=0.0)
    max_consecutive_ik_failures: int = Field(5, ge=1)
    min_base_height_m: float = Field(0.20, ge=0.0)
    max_base_tilt_deg: float = Field(30.0, gt=0.0)
    joint_limit_margin_deg: float = Field(0.5, ge=0.0)
    settle_s: float = Field(1.0, ge=0.0)
    # no landing (so no advance of the phase s) for this long is a stalled walk (null: 3 steps)
    max_step_gap_s: float | None = Field(None, gt=0.0)
    # a landing the kinematics see counts only once the feet's pressure sensors saw the swing
    # foot bear no weight in the step and bear weight now (a foot that never gave up its weight
    # did not step, one that bears none is not down; see nao_lab.estimation.weight_shift);
    # robots without contact sensing land by the kinematics
    landing_needs_weight_shift: bool = True
    # the kinematics' landings refused for this long (the weight does not move) stop the
    # trial standing (weight_not_moved), before the stall watchdog's gap [s]
    max_unmoved_landing_s: float = Field(1.0, gt=0.0)
    # seconds of log that must always fit on the disk; below that the trial stops (disk_low)
    disk_reserve_s: float = Field(10.0, ge=0.0)

    @field_validator("realtime", mode="before")
    @classmethod
    def _yaml_on_off(cls, value: object) -> object:
        # YAML reads an unquoted on/off (and true/false) as a boolean
        return {True: "auto", False: "off"}.get(value, value) if isinstance(value, bool) else value


class NaoqiSection(_Strict):
    """`--robot naoqi`: the link to NAO and how targets reach its joints."""

    url: str = "tcp://127.0.0.1:9559"
    mode: Literal["almotion", "dcm"] = "almotion"
    # 1.0: ALMotion may move each joint at its full speed, so NAO follows the gait's own joint
    # speeds (its hip and ankle-roll targets reach 100 % of the limit at step switches)
    fraction_max_speed: float = Field(1.0, gt=0.0, le=1.0)
    call_deadline_s: float = Field(0.02, gt=0.0, le=1.0)
    max_missed_deadlines: int = Field(25, ge=1)
    # a joint reading older than this is not used: the tick holds its target (null: 2 periods)
    max_reading_age_s: float | None = Field(None, gt=0.0, le=1.0)
    read_lead_s: float = Field(0.004, ge=0.0, le=0.019)
    transition_speed_fraction: float = Field(0.25, gt=0.0, le=1.0)
    posture_speed: float = Field(0.5, gt=0.0, le=1.0)
    min_battery_percent: float = Field(20.0, ge=0.0, le=100.0)
    fsr_contact_kg: float = Field(0.8, gt=0.0)
    fsr_release_kg: float = Field(0.4, ge=0.0)
    # FSR totals of both feet below this are implausible for a robot on its feet (a peer that
    # does not simulate them): the landing then uses the kinematics alone [kg]
    fsr_min_total_kg: float = Field(1.5, ge=0.0)

    @model_validator(mode="after")
    def _hysteresis_is_ordered(self) -> NaoqiSection:
        if self.fsr_release_kg >= self.fsr_contact_kg:
            raise ValueError(f"fsr_release_kg ({self.fsr_release_kg}) must be below fsr_contact_kg ({self.fsr_contact_kg})")
        return self


class PushSection(_Strict):
    """A shove on the physics NAO's torso (see nao_lab.robot.mujoco_robot.Push)."""

    at_s: float | None = Field(None, ge=0.0)  # None: the middle of the trial
    at_spread_s: float = Field(0.0, ge=0.0, le=10.0)  # the time drawn within +-this of at_s, by the seed (pushes at every phase of a step)
    impulse_n_s: float = Field(0.5, ge=0.0, le=20.0)
    direction_deg: float = 90.0  # from X_W: 0 forward, 90 to the left
    duration_s: float = Field(0.1, gt=0.0, le=2.0)


class MujocoSection(_Strict):
    """`--robot mujoco`: the physics of the simulated NAO (nao_lab.model.mjcf) and what it
    meets; the controller always keeps the nominal model."""

    timestep_s: float = Field(_M.timestep_s, gt=0.0, le=0.005)
    floor_friction: float = Field(_M.floor_friction, gt=0.0, le=5.0)
    servo_time_constant_s: float = Field(_S.time_constant_s, gt=0.0, le=0.5)
    servo_velocity_gain_ratio: float = Field(_S.velocity_gain_ratio, ge=0.0, le=20.0)
    servo_torque_scale: float = Field(_S.torque_scale, gt=0.0, le=1.0)
    # NAOqi joint name -> a further share of that servo's limit, in (0, 1] (a weak or worn
    # motor; e.g. {LHipRoll: 0.5, RHipRoll: 0.5} stalls the weight shift)
    servo_joint_torque_scales: dict[str, float] = Field(default_factory=dict)
    # the current limit at stiffness 1: "rated", the URDF's effort limits (3.0-3.3 N m at the
    # legs); "stall", the motors' stall torques through the gearbox (2-3x those)
    servo_torque_limit: Literal["stall", "rated"] = _S.torque_limit
    gearbox_efficiency: float = Field(_S.gearbox_efficiency, gt=0.0, le=1.0)  # see nao_lab.model.params.GEARBOX_EFFICIENCY
    motor_ambient_c: float = Field(AMBIENT_TEMPERATURE_C, ge=-20.0, le=60.0)  # the room the motors cool to
    motor_initial_c: float | None = Field(None, ge=-20.0, le=120.0)  # the motors at the start (None: the room's)
    link_mass_scale: float = Field(1.0, ge=0.5, le=1.5)  # every link's mass and inertia times this
    link_mass_error: float = Field(0.0, ge=0.0, le=0.5)  # ... and each its own factor within +-this, by the seed
    inertial_bias_sigma_deg: float = Field(0.0, ge=0.0, le=10.0)  # the inertial unit's fixed AngleX, AngleY offsets, drawn by the seed
    inertial_noise_sigma_deg: float = Field(0.0, ge=0.0, le=5.0)  # ... and white noise on each reading
    push: PushSection | None = None

    @field_validator("servo_joint_torque_scales")
    @classmethod
    def _known_joints_within_their_limit(cls, scales: dict[str, float]) -> dict[str, float]:
        for joint, scale in scales.items():
            if joint not in JOINT_NAMES:
                raise ValueError(f"{joint!r} is no joint (NAOqi names, e.g. LHipRoll)")
            if not 0.0 < scale <= 1.0:
                raise ValueError(f"{joint}: {scale} is outside (0, 1]")
        return scales


class VisionSection(_Strict):
    """Camera, calibration, floor markers and foot tags; null (or left out) means the shipped default."""

    calibration: str | None = None
    feet: str | None = None
    layout: str | None = None
    method: Literal["plane", "floor"] = "plane"
    # the camera check (nao_lab.vision.camera_check): the calibration's floor markers re-detected
    # in a whole frame this often during a trial [Hz] (0: never), and their drift against the
    # calibration [px] that warns (a static synthetic camera: 0.1 px; a calibration's own residual,
    # refused above 2 mm RMS, up to about 1.5 px) and that stops the trial [mm on the floor, what
    # the foot estimate is off by] (camera_moved; a 5 mm knock reads 5.0 mm)
    camera_check_hz: float = Field(1.0, ge=0.0, le=30.0)
    camera_moved_warn_px: float = Field(2.0, gt=0.0)
    camera_moved_abort_mm: float = Field(4.0, gt=0.0)
    # past camera_moved_abort_mm, re-solve the camera pose from the markers and go on (logged)
    # instead of stopping the trial
    recalibrate_live: bool = False


# The webcam's faults: defaults and meanings live with the effects (nao_lab.vision.webcam_effects).
class MotionBlurEffect(_Strict):
    """camera.effects.motion_blur: the moving feet smeared over the exposure (see MotionBlur)."""

    exposure_s: float = Field(MotionBlur.exposure_s, gt=0.0, le=0.5)
    samples: int = Field(MotionBlur.samples, ge=2, le=MAX_SUBFRAME_SAMPLES)


class NoiseEffect(_Strict):
    """camera.effects.noise: the sensor noise at a webcam's sigma (see SensorNoise)."""

    sigma_dn: float = Field(SensorNoise.sigma_dn, ge=0.0, le=40.0)


class AutoExposureEffect(_Strict):
    """camera.effects.auto_exposure: gain steps as the auto-exposure hunts (see AutoExposure)."""

    period_s: float = Field(AutoExposure.period_s, gt=0.0)
    step_fraction: float = Field(AutoExposure.step_fraction, ge=0.0, le=0.2)
    max_steps: int = Field(AutoExposure.max_steps, ge=0, le=4)


class MjpegEffect(_Strict):
    """camera.effects.mjpeg: the JPEG the webcam sends (see Mjpeg)."""

    quality: int = Field(Mjpeg.quality, ge=10, le=100)


class RollingShutterEffect(_Strict):
    """camera.effects.rolling_shutter: rows read out one after the other (see RollingShutter)."""

    readout_s: float = Field(RollingShutter.readout_s, gt=0.0, le=0.2)


class FrameFaultsEffect(_Strict):
    """camera.effects.frame_faults: frames dropped or duplicated (see FrameFaults)."""

    drop_probability: float = Field(FrameFaults.drop_probability, ge=0.0, lt=1.0)
    duplicate_probability: float = Field(FrameFaults.duplicate_probability, ge=0.0, le=1.0)


class PoseEffect(_Strict):
    """camera.effects.pose: the camera knocked at at_s, or drifting from it (see PoseChange)."""

    kind: Literal["knock", "drift"] = PoseChange.kind
    at_s: float | None = Field(PoseChange.at_s, ge=0.0)  # None: a knock at 10 s, a drift from the start
    translation_mm: tuple[float, float, float] = PoseChange.translation_mm
    rotation_mrad: tuple[float, float, float] = PoseChange.rotation_mrad
    rate_mm_s: float = PoseChange.rate_mm_s
    direction: tuple[float, float, float] = PoseChange.direction
    rate_mrad_s: float = PoseChange.rate_mrad_s
    axis: tuple[float, float, float] = PoseChange.axis


class CameraEffectsSection(_Strict):
    """The synthetic camera's webcam faults, each off by default (false or null); true is a
    typical webcam's setting, a mapping sets the effect's parameters. Seeded by the trial's seed."""

    motion_blur: MotionBlurEffect | None = None
    noise: NoiseEffect | None = None
    auto_exposure: AutoExposureEffect | None = None
    mjpeg: MjpegEffect | None = None
    rolling_shutter: RollingShutterEffect | None = None
    frame_faults: FrameFaultsEffect | None = None
    pose: PoseEffect | None = None

    @field_validator("*", mode="before")
    @classmethod
    def _on_off(cls, value: object) -> object:
        # true: the effect at its typical setting; false: off
        return {True: {}, False: None}.get(value, value) if isinstance(value, bool) else value


class CameraSection(_Strict):
    """The synthetic and the rendered camera (a device or a recording has its own faults)."""

    effects: CameraEffectsSection = CameraEffectsSection()
    # --camera mujoco draws the robot's body, which hides the foot tags where it would on a lab
    # floor; false draws the feet and their tags alone (the rendering without the occlusions)
    rendered_body: bool = True


class NaoLabConfig(_Strict):
    """A whole experiment configuration (configs/default.yaml)."""

    name: str = "default"
    robot: RobotSection = RobotSection()
    gait: str = "gaits/default.yaml"
    trajectory: Trajectory = LinearTrajectory()
    initial_error_m: float = 0.01
    controller: ControllerSection = ControllerSection()
    mock: MockSection = MockSection()
    simulate: SimulateSection = SimulateSection()
    trial: TrialSection = TrialSection()
    naoqi: NaoqiSection = NaoqiSection()
    mujoco: MujocoSection = MujocoSection()
    vision: VisionSection = VisionSection()
    camera: CameraSection = CameraSection()


class LoadedConfig:
    """A validated config with its gait and x_d(t) built.

    Attributes:
        path: The config file.
        config: The typed config.
        gait: The gait it names.
        xd: The x_d(t) profile.
    """

    def __init__(self, path: Path, config: NaoLabConfig, gait: Gait, xd: XdProfile):
        self.path = path
        self.config = config
        self.gait = gait
        self.xd = xd

    def controller_config(self, open_loop: bool = False) -> ControllerConfig:
        """The controller settings, with the open-loop switch."""
        return ControllerConfig(open_loop=open_loop, **self.config.controller.model_dump())

    @property
    def tip_deadband_rad(self) -> float | None:
        """The base estimate's tilt dead band (None: the stance sole is taken flat) [rad]."""
        degrees = self.config.trial.tip_deadband_deg
        return None if degrees is None else math.radians(degrees)

    def max_step_gap_s(self, duration_s: float) -> float | None:
        """The stall watchdog's gap [s]: the config's, else three step durations at x_d(t)'s
        mean speed over ``duration_s`` (None: x_d(t) stands still, nothing to watch)."""
        if self.config.trial.max_step_gap_s is not None:
            return self.config.trial.max_step_gap_s
        speed_m_s = abs(self.xd.position(duration_s) - self.xd.position(0.0)) / duration_s
        if speed_m_s <= 1e-6:
            return None
        return 3.0 * self.gait.step_length_m / speed_m_s

    def resolve(self, relative: str | None) -> Path | None:
        """A path the config file gives, relative to that file (None stays None: the shipped default)."""
        if relative is None:
            return None
        path = Path(relative).expanduser()
        return path if path.is_absolute() else self.path.parent / path

    def synthetic_effects(self) -> SyntheticEffects:
        """The synthetic camera's effects: its own, with the webcam faults of camera.effects.

        camera.effects.noise is the one source of the noise's sigma when it is on (it sets
        SyntheticEffects.noise_sigma, the same noise bank); off, the camera's own sigma stays.
        The effects' clock is the camera's frame counter at trial.camera_fps.
        """
        e = self.config.camera.effects

        def built(kind, section):
            return None if section is None else kind(**section.model_dump())

        webcam = WebcamEffects(
            motion_blur=built(MotionBlur, e.motion_blur),
            auto_exposure=built(AutoExposure, e.auto_exposure),
            mjpeg=built(Mjpeg, e.mjpeg),
            rolling_shutter=built(RollingShutter, e.rolling_shutter),
            frame_faults=built(FrameFaults, e.frame_faults),
            pose=built(PoseChange, e.pose),
            frame_period_s=1.0 / self.config.trial.camera_fps,
        )
        if e.noise is None:
            return SyntheticEffects(webcam=webcam)
        return SyntheticEffects(noise_sigma=SensorNoise(**e.noise.model_dump()).sigma_dn, webcam=webcam)

    def mock_disturbances(self, seed: int) -> MockDisturbances:
        """The mock's departures from the nominal NAO and its disturbances, seeded."""
        m = self.config.mock
        return MockDisturbances(
            ideal=m.ideal,
            link_scale_range=m.link_scale_range,
            encoder_offset_sigma_rad=math.radians(m.encoder_offset_sigma_deg),
            servo_time_constant_s=m.servo_time_constant_s,
            servo_time_constant_range_s=(m.servo_time_constant_min_s, m.servo_time_constant_max_s),
            step_shortfall=m.step_shortfall,
            step_shortfall_sigma=m.step_shortfall_sigma,
            landing_slip_sigma_m=m.landing_slip_sigma_m,
            landing_slip_yaw_sigma_rad=math.radians(m.landing_slip_yaw_sigma_deg),
            touchdown_s=m.touchdown_s,
            encoder_noise_sigma_rad=math.radians(m.encoder_noise_sigma_deg),
            seed=seed,
        )


def default_config_path() -> Path:
    """configs/default.yaml, as installed with the package."""
    return Path(str(resources.files("nao_lab.configs").joinpath("default.yaml")))


_TRAJECTORY_KINDS = ("linear", "piecewise_linear", "varying_speed")


def _field_path(location: tuple) -> str:
    return ".".join(str(p) for p in location if p not in _TRAJECTORY_KINDS)


def _section_model(location: tuple) -> type[BaseModel] | None:
    """The model that holds the field at ``location`` (for 'did you mean')."""
    model: type[BaseModel] | None = NaoLabConfig
    for part in location[:-1]:
        if part in _TRAJECTORY_KINDS:
            model = {"linear": LinearTrajectory, "piecewise_linear": PiecewiseLinearTrajectory, "varying_speed": VaryingSpeedTrajectory}[part]
            continue
        field = model.model_fields.get(str(part)) if model is not None else None
        annotation = field.annotation if field is not None else None
        # an optional section (X | None) holds the fields of X
        annotation = next((a for a in getattr(annotation, "__args__", ()) if isinstance(a, type) and issubclass(a, BaseModel)), annotation)
        model = annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None
    return model


def _validation_message(error: dict) -> str:
    message = error["msg"]
    if error["type"] == "extra_forbidden":
        name = str(error["loc"][-1])
        model = _section_model(tuple(error["loc"]))
        valid = sorted(model.model_fields) if model is not None else []
        close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
        message = f"unknown field '{name}'"
        message += f"; did you mean '{close[0]}'?" if close else (f"; valid fields: {', '.join(valid)}" if valid else "")
    return message


def build_xd(trajectory: LinearTrajectory | PiecewiseLinearTrajectory | VaryingSpeedTrajectory) -> XdProfile:
    """The x_d(t) profile a trajectory section describes."""
    if isinstance(trajectory, LinearTrajectory):
        return LinearXd(trajectory.speed_m_s, trajectory.offset_m)
    if isinstance(trajectory, PiecewiseLinearTrajectory):
        times = tuple(t for t, _ in trajectory.waypoints)
        positions = tuple(x for _, x in trajectory.waypoints)
        return PiecewiseLinearXd(times, positions, trajectory.blend_s)
    return VaryingSpeedXd(trajectory.speed_m_s, trajectory.offset_m, trajectory.amplitude_m, trajectory.period_s)


@dataclass(frozen=True)
class LibraryGait:
    """One gait of the shipped library (configs/gaits/library.yaml).

    Attributes:
        path: The gait file.
        speed_m_s: The mean walking speed x_d' it was designed for [m/s].
    """

    path: Path
    speed_m_s: float

    @property
    def name(self) -> str:
        """What a user calls it: its file's name without the suffix (``default``, ``walk_0.03_m_s``)."""
        return self.path.stem


def gait_library() -> list[LibraryGait]:
    """The shipped gait library, by increasing design speed."""
    directory = default_config_path().parent / "gaits"
    index = directory / "library.yaml"
    raw = read_yaml(index, "gait library")
    entries = raw.get("gaits") if isinstance(raw, dict) else None
    if not isinstance(entries, list) or not entries:
        raise ConfigError("must list the gaits as [{file, speed_m_s}, ...]", path=index, field="gaits")
    library = []
    for i, entry in enumerate(entries):
        if not (isinstance(entry, dict) and isinstance(entry.get("file"), str) and isinstance(entry.get("speed_m_s"), (int, float))):
            raise ConfigError("each gait needs a file name and its speed_m_s", path=index, field=f"gaits[{i}]")
        library.append(LibraryGait(directory / entry["file"], float(entry["speed_m_s"])))
    return sorted(library, key=lambda g: g.speed_m_s)


def nearest_library_gait(speed_m_s: float) -> LibraryGait:
    """The library's gait designed for the speed closest to ``speed_m_s`` [m/s] (the slower on a tie)."""
    return min(gait_library(), key=lambda g: abs(g.speed_m_s - speed_m_s))


def resolve_gait(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """The gait file a user names: a file of theirs, else a library gait, from any directory.

    A file wins (a relative path is taken from ``relative_to``, else the current directory);
    otherwise the library's gait whose name it is (``default``), or whose shipped path it ends
    (``default.yaml``, ``gaits/default.yaml``, ``configs/gaits/default.yaml``, as the shipped
    config and the source tree write it).

    Raises:
        ConfigError: Neither; the message lists the library's names.
    """
    written = Path(name_or_path).expanduser()
    path = written if written.is_absolute() or relative_to is None else relative_to / written
    if path.is_file():
        return path
    library = gait_library()
    if not written.is_absolute():
        for entry in library:
            if str(name_or_path) == entry.name or entry.path.parts[-len(written.parts) :] == written.parts:
                return entry.path
    raise ConfigError(f"gait file not found, nor a gait of the library ({', '.join(g.name for g in library)})", path=path)


def load_config(path: str | Path | None = None, check_duration_s: float = 120.0) -> LoadedConfig:
    """Read, validate and build a config file (the embedded default when ``path`` is None).

    Args:
        path: The YAML file.
        check_duration_s: x_d(t) is checked to be C1 over [0, this] [s].

    Raises:
        ConfigError: Naming the file and the field at fault.
    """
    path = default_config_path() if path is None else Path(path)
    raw = read_yaml(path, "config file")
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError("a config file must be a mapping", path=path)
    trajectory = raw.get("trajectory")
    if isinstance(trajectory, dict) and "kind" not in trajectory:
        raw = dict(raw, trajectory=dict(trajectory, kind="linear"))  # the paper's straight x_d(t)
    try:
        config = NaoLabConfig.model_validate(raw)
    except ValidationError as error:
        first = error.errors()[0]
        raise ConfigError(_validation_message(first), path=path, field=_field_path(first["loc"])) from None
    try:
        xd = build_xd(config.trajectory)
        check_c1(xd, check_duration_s)
    except ConfigError as error:
        raise ConfigError(str(error), path=path) from None
    if "gait" in raw:
        # the gait the user wrote (a file relative to the user's file, or a library gait's name) always wins
        gait_path = resolve_gait(config.gait, relative_to=path.parent)
    else:
        # none written: the shipped library's gait designed for the speed closest to x_d's mean
        duration_s = config.trial.duration_s
        mean_speed_m_s = (xd.position(duration_s) - xd.position(0.0)) / duration_s
        entry = nearest_library_gait(mean_speed_m_s)
        gait_path = entry.path
        logging.getLogger(__name__).info(
            "%s names no gait: %s, designed for %.3f m/s, the library's closest to x_d's mean speed %.4f m/s over %.0f s",
            path,
            gait_path.name,
            entry.speed_m_s,
            mean_speed_m_s,
            duration_s,
        )
    gait = load_gait(gait_path)
    return LoadedConfig(path, config, gait, xd)
