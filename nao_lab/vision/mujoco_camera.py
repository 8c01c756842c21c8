"""The overhead webcam rendered by MuJoCo from the physics scene (``--camera mujoco``).

MuJoCo's offscreen renderer (``mujoco.Renderer``, headless through EGL or OSMesa) draws the
render model of :mod:`nao_lab.vision.mujoco_scene` (the physics NAO with its shells, the foot
tags, the floor's markers and texture, the lamps and their shadows) in the physics robot's
pose, as the calibration's camera sees it:

- **Pose and intrinsics.** MuJoCo's camera is an ideal pinhole with square pixels and its
  principal point at the image centre. It renders an undistorted image a little larger than
  the webcam's (every pixel of the webcam's image has its ray inside it), at the larger of
  the two focal lengths; one ``cv2.remap`` then takes it to the calibration's camera matrix
  and lens distortion, pixel by pixel.
- **The physics' instant.** A physics step computes the bodies' poses before it integrates
  the joints, and the ground truth (the world state) reads those poses: the camera renders the
  configuration one step back from the robot's ``qpos`` (``mj_integratePos`` by ``-dt`` with
  the step's velocities), the instant the truth is of.
- **Effects.** ``camera.effects`` applies as on the synthetic camera (the same
  :class:`~nao_lab.vision.synthetic_camera.SyntheticEffects`): optics blur, exposure gain and
  sensor noise, MJPEG, auto-exposure, frame faults and the camera's knock or drift (the
  MuJoCo camera is moved; the tracker keeps the calibration). Motion blur and the rolling
  shutter render the scene at sub-frame instants (the configuration extrapolated with the
  joints' velocities) and weigh them per row (:func:`~nao_lab.vision.webcam_effects.subframe_weights`):
  each instant is a whole render, so they multiply the frame's cost.

Rendering is slow on a machine without a GPU: Mesa's llvmpipe (EGL) renders a 1080p frame
with its shadows in about 140 ms on two cores (400 ms with the cores shared), several times a
30 fps frame period: the rendered camera runs in simulated time (``--fast``) only.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import dataclass

import numpy as np

from nao_lab.errors import CameraError
from nao_lab.model.params import RobotParams
from nao_lab.vision.calibration import FloorCalibration
from nao_lab.vision.camera import Camera, Frame
from nao_lab.vision.camera_model import PinholeCamera
from nao_lab.vision.feet import SIDES, FeetConfig
from nao_lab.vision.layout import MarkerLayout
from nao_lab.vision.mujoco_scene import HIDDEN_GROUP, LAMPS, SHADOW_MAP_SIZE, SHELL_GROUP, foot_tag_geom, render_model_xml
from nao_lab.vision.sensor_exposure import SensorExposure, expose
from nao_lab.vision.synthetic_camera import FootTagView, FootTruth, SyntheticEffects, SyntheticGroundTruth
from nao_lab.vision.webcam_effects import moved_transform, quantized_offset, subframe_weights
from nao_lab.world import WorldState

#: The ``--camera`` name of the rendered camera.
RENDERED = "mujoco"
#: Headless OpenGL backends tried, in order.
GL_BACKENDS = ("egl", "osmesa")
#: Margin of the undistorted render beyond the rays of the webcam's pixels [px].
RENDER_MARGIN_PX = 4
#: Points on a foot tag's black square (per side) whose rays are cast for its occlusion.
OCCLUSION_GRID = 5


class RenderError(CameraError):
    """This machine cannot render the camera (no headless OpenGL)."""


def _probe(backend: str) -> str | None:
    """None when a MuJoCo GL context of ``backend`` can be made here, else why not (one line)."""
    code = "import mujoco; context = mujoco.GLContext(16, 16); context.make_current(); context.free()"
    try:
        result = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, MUJOCO_GL=backend), capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as error:
        return f"{type(error).__name__}: {error}"
    if result.returncode == 0:
        return None
    lines = [line for line in result.stderr.strip().splitlines() if line.strip()]
    return lines[-1][:200] if lines else f"exit {result.returncode}"


def choose_gl_backend() -> str:
    """The headless OpenGL backend MuJoCo renders with, set in ``MUJOCO_GL`` (MuJoCo reads it
    when first imported: call this before). A ``MUJOCO_GL`` already set is the only one tried;
    else EGL, then OSMesa. Once MuJoCo is imported its backend is fixed: that one is checked.

    Raises:
        RenderError: No backend works here (the message names each and why).
    """
    imported = "mujoco" in sys.modules
    given = os.environ.get("MUJOCO_GL", "").strip().lower()
    candidates = (given,) if given or imported else GL_BACKENDS
    failures = []
    for backend in candidates:
        why = _probe(backend or "glfw")
        if why is None:
            if not imported:
                os.environ["MUJOCO_GL"] = backend
            return backend or "glfw"
        failures.append(f"MUJOCO_GL={backend or '(unset)'}: {why}")
    raise RenderError("--camera mujoco: this machine cannot render headless (" + "; ".join(failures) + "); install Mesa's libEGL or libOSMesa")


@dataclass(frozen=True)
class RenderSettings:
    """What the rendered camera is, for the log's metadata."""

    gl_backend: str
    image_size: tuple[int, int]
    render_size: tuple[int, int]
    focal_px: float
    mujoco_version: str
    body: bool = True

    def to_metadata(self) -> dict[str, str]:
        import json

        return {
            "renderer": "mujoco.Renderer (offscreen)",
            "mujoco": self.mujoco_version,
            "gl_backend": self.gl_backend,
            "resolution": f"{self.image_size[0]}x{self.image_size[1]}",
            "render_size": f"{self.render_size[0]}x{self.render_size[1]}",
            "render_focal_px": f"{self.focal_px:.3f}",
            "distortion": "cv2.remap to the calibration's camera matrix and distortion",
            "lights": json.dumps([lamp.to_dict() for lamp in LAMPS]),
            "shadows": f"on (shadow map {SHADOW_MAP_SIZE} texels, lamp 0)",
            "body": "drawn (its legs and arms hide the foot tags)" if self.body else "hidden (the feet and tags alone)",
        }


class MujocoCamera(Camera):
    """The webcam's frames of the physics scene, rendered by MuJoCo from the world states it is
    given (a MuJoCo world's carry its physics: in the trial's process or another).

    Args:
        robot_mjcf: The physics robot's MJCF (the render model keeps its qpos layout).
        params: The robot's parameter table.
        camera: The posed camera (the calibration's intrinsics and pose).
        layout: The floor markers drawn.
        feet: The foot tags drawn.
        effects: The sensor and webcam effects (as the synthetic camera's).
        seed: Seed of the floor texture and every random effect.
        gl_backend: The backend :func:`choose_gl_backend` chose (for the metadata).
        show_body: Draw the robot's shells (False: the feet and tags alone, nothing hides them).
    """

    def __init__(
        self,
        robot_mjcf: str,
        params: RobotParams,
        camera: PinholeCamera,
        layout: MarkerLayout,
        feet: FeetConfig,
        effects: SyntheticEffects | None = None,
        seed: int = 0,
        gl_backend: str | None = None,
        show_body: bool = True,
    ):
        import cv2

        self._frame_physics: tuple[np.ndarray, np.ndarray] | None = None  # the frame's (qpos, qvel)
        self.camera = self._nominal_camera = camera
        self.layout = layout
        self.feet = feet
        self.effects = effects if effects is not None else SyntheticEffects()
        self.seed = int(seed)
        self._index = 0
        self._delivered: tuple[np.ndarray, SyntheticGroundTruth] | None = None
        self._pose_offset: tuple[tuple[float, ...], tuple[float, ...]] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        width, height = camera.image_size
        # the undistorted render: the rays of every webcam pixel, at the larger focal length
        grid = np.stack(np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)), axis=-1).reshape(-1, 2)
        normalized = camera.intrinsics.undistort_to_normalized(grid)
        matrix = camera.intrinsics.camera_matrix
        self._focal_px = float(max(matrix[0, 0], matrix[1, 1]))
        half_x = int(math.ceil(np.abs(normalized[:, 0]).max() * self._focal_px)) + RENDER_MARGIN_PX
        half_y = int(math.ceil(np.abs(normalized[:, 1]).max() * self._focal_px)) + RENDER_MARGIN_PX
        self._render_size = (2 * half_x, 2 * half_y)
        # OpenGL's image centre is (size / 2 - 0.5) in OpenCV's pixel coordinates
        map_x = (normalized[:, 0] * self._focal_px + half_x - 0.5).reshape(height, width).astype(np.float32)
        map_y = (normalized[:, 1] * self._focal_px + half_y - 0.5).reshape(height, width).astype(np.float32)
        self._maps = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

        import mujoco

        self._mujoco = mujoco
        xml, assets = render_model_xml(robot_mjcf, params, layout, feet, self.seed, self._render_size)
        self.model = mujoco.MjModel.from_xml_string(xml, assets)
        self.data = mujoco.MjData(self.model)
        try:
            self._renderer = mujoco.Renderer(self.model, self._render_size[1], self._render_size[0])
        except Exception as error:
            backend = os.environ.get("MUJOCO_GL", "(unset)")
            raise RenderError(f"--camera mujoco: MuJoCo cannot render offscreen with MUJOCO_GL={backend} ({type(error).__name__}: {error})") from None
        # what is drawn, and so what the occlusion rays can meet: groups 0-2 but the hidden physics shapes
        self._option = mujoco.MjvOption()
        self._option.geomgroup[HIDDEN_GROUP] = 0
        self._option.geomgroup[SHELL_GROUP] = int(show_body)
        self._shown_groups = np.array(self._option.geomgroup, dtype=np.uint8)
        self._tag_geoms = {side: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, foot_tag_geom(side)) for side in SIDES}
        self._exposure = SensorExposure(self.effects, self.seed, camera.image_size)  # the synthetic camera's model and streams
        self.settings = RenderSettings(
            gl_backend or os.environ.get("MUJOCO_GL", ""), camera.image_size, self._render_size, self._focal_px, mujoco.__version__, show_body
        )

    # ------------------------------------------------------------------ Camera
    @property
    def image_size(self) -> tuple[int, int]:
        return self.camera.image_size

    def read(self) -> Frame:
        raise CameraError("the rendered camera is driven by the trial: it renders the state it is given (render)")

    def _close(self) -> None:
        renderer, self._renderer = getattr(self, "_renderer", None), None
        if renderer is not None:
            renderer.close()

    # ------------------------------------------------------------------ rendering
    def _place_camera(self, index: int) -> None:
        """The webcam where the pose effect has it at frame ``index``."""
        pose = self.effects.webcam.pose
        if pose is None:
            return
        offset = quantized_offset(pose, self.effects.webcam.time_s(index))
        if offset != self._pose_offset:
            self._pose_offset = offset
            nominal = self._nominal_camera
            self.camera = PinholeCamera(nominal.intrinsics, moved_transform(nominal.transform_camera_to_world, *offset), name=nominal.name)

    def _configuration(self, dt_s: float = 0.0) -> None:
        """Pose the render model at the physics' instant, ``dt_s`` after it (its velocities held)."""
        mujoco = self._mujoco
        qpos, qvel = self._frame_physics
        data = self.data
        data.qpos[:] = qpos
        # one step back: the instant the world state's poses are of
        mujoco.mj_integratePos(self.model, data.qpos, np.asarray(qvel, dtype=np.float64), dt_s - self.model.opt.timestep)
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)

    def _draw(self) -> np.ndarray:
        """One undistorted RGB render of the model as posed."""
        renderer = self._renderer
        renderer.update_scene(self.data, scene_option=self._option)
        scene = renderer.scene
        # the webcam's pose and frustum in place of the viewer's (both eyes: no stereo)
        transform = self.camera.transform_camera_to_world
        forward, up = transform[:3, 2], -transform[:3, 1]
        for eye in scene.camera:
            eye.pos[:] = transform[:3, 3]
            eye.forward[:] = forward
            eye.up[:] = up
            eye.frustum_center = 0.0
            half_height = eye.frustum_near * self._render_size[1] / (2.0 * self._focal_px)
            eye.frustum_bottom, eye.frustum_top = -half_height, half_height
            eye.orthographic = 0
        return renderer.render()

    def render(self, state: WorldState, index: int) -> tuple[np.ndarray, SyntheticGroundTruth]:
        """Image (BGR) and ground truth of frame ``index``: ``state``, the world state of this
        instant, drawn from its physics (its ``qpos`` and ``qvel``) and the truth the frame is
        scored against.

        Raises:
            CameraError: The state carries no physics (it is not a MuJoCo world's).
        """
        import cv2

        effects = self.effects
        webcam = effects.webcam
        self._place_camera(index)
        fault = webcam.frame_faults.fault(self.seed, index) if webcam.frame_faults is not None else None
        if fault is not None and self._delivered is not None:
            image, truth = self._delivered
            return image.copy(), SyntheticGroundTruth(truth.world_state, truth.feet, truth.marker_corners_px, truth.exposure_gain, fault)
        if state is None or state.physics is None:
            raise CameraError(
                "--camera mujoco draws a MuJoCo world, and this robot publishes none (a real NAO, or an emulator "
                "without the physics): use --robot mujoco, or a NAOqi emulator started with fake-naoqi --world mujoco"
            )
        self._frame_physics = state.physics
        if webcam.needs_motion:
            undistorted = self._draw_over_exposure()
        else:
            self._configuration()
            undistorted = self._draw()
        rgb = cv2.remap(undistorted, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        if effects.blur_sigma_px > 0:
            cv2.GaussianBlur(image, (0, 0), effects.blur_sigma_px, dst=image)
        gain, noise = self._exposure.of_frame(index)
        image = expose(image, gain, noise)
        if webcam.mjpeg is not None:
            image = webcam.mjpeg.round_trip(image)
        if webcam.needs_motion:
            self._configuration()  # back to the frame's own instant, for the truth's occlusion rays
        truth = SyntheticGroundTruth(state, self._feet_truth(state), self._marker_corners(), gain)
        if webcam.frame_faults is not None:
            self._delivered = (image.copy(), truth)
        return image, truth

    def _draw_over_exposure(self) -> np.ndarray:
        """The scene integrated over each row's exposure (motion blur, rolling shutter)."""
        webcam = self.effects.webcam
        exposure_s = webcam.motion_blur.exposure_s if webcam.motion_blur is not None else 0.0
        height = self._render_size[1]
        rows = np.arange(height, dtype=np.float64)
        # the render's rows against the webcam's: the same image rows but for the margin
        row_times_s = (
            webcam.rolling_shutter.row_time_s(rows - (height - self.camera.image_size[1]) / 2, self.camera.image_size[1])
            if webcam.rolling_shutter is not None
            else np.zeros(height)
        )
        first_s, last_s = float(row_times_s.min()) - exposure_s / 2, float(row_times_s.max()) + exposure_s / 2
        count = webcam.motion_blur.samples if webcam.motion_blur is not None else 5
        instants_s = np.linspace(first_s, last_s, count)
        weights = subframe_weights(instants_s, row_times_s, exposure_s).astype(np.float32)
        total = np.zeros((height, self._render_size[0], 3), dtype=np.float32)
        for k, dt_s in enumerate(instants_s):
            self._configuration(float(dt_s))
            total += self._draw().astype(np.float32) * weights[:, k, None, None]
        return np.clip(np.rint(total), 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------ truth
    def _marker_corners(self) -> dict[int, np.ndarray]:
        width, height = self.camera.image_size
        corners = {}
        for marker in self.layout.all_markers:
            projected = self.camera.project(marker.corners_in_world())
            if np.all((projected >= 0) & (projected <= [width - 1, height - 1])):
                corners[marker.tag_id] = projected
        return corners

    def tag_hidden_share(self, side: str) -> float:
        """Share of the ``side`` foot tag's black square hidden from the camera by something
        else of the scene now (rays cast from the camera to a grid on the tag)."""
        mujoco = self._mujoco
        geom = self._tag_geoms[side]
        rotation, centre = self.data.geom_xmat[geom].reshape(3, 3), self.data.geom_xpos[geom]
        foot = self.feet.foot(side)
        top = centre + rotation[:, 2] * float(self.model.geom_size[geom][2])
        steps = (np.arange(OCCLUSION_GRID) + 0.5) / OCCLUSION_GRID - 0.5
        origin = np.asarray(self.camera.position_in_world_m, dtype=np.float64)
        hidden = 0
        hit = np.zeros(1, dtype=np.int32)
        for u in steps:
            for v in steps:
                point = top + foot.size_m * (u * rotation[:, 0] + v * rotation[:, 1])
                direction = point - origin
                distance = float(np.linalg.norm(direction))
                # the first surface along the ray; the tag itself (or nothing before it) is seen
                found = mujoco.mj_ray(self.model, self.data, origin, direction / distance, self._shown_groups, 1, -1, hit)
                if found >= 0 and hit[0] != geom and found < distance - 1e-4:
                    hidden += 1
        return hidden / OCCLUSION_GRID**2

    def _feet_truth(self, state: WorldState) -> dict[str, FootTruth]:
        feet_truth = {}
        for side in SIDES:
            foot = self.feet.foot(side)
            view = FootTagView.of(self.camera, foot, state, side)
            feet_truth[side] = view.truth(side, foot.tag_id, dropped=False, occluded=view.in_view and self.tag_hidden_share(side) > 0.0)
        return feet_truth


@dataclass(frozen=True)
class RenderedCameraSpec:
    """What builds a :class:`MujocoCamera` anywhere (picklable: a live trial's vision process
    renders its own), with the states it is given carrying the physics.

    Attributes:
        robot_mjcf: The physics robot's MJCF.
        params: The robot's parameter table.
        calibration: The floor calibration whose intrinsics and pose the camera takes.
        gl_backend: The headless OpenGL backend (``MUJOCO_GL``).
        show_body: Draw the robot's shells.
    """

    robot_mjcf: str
    params: RobotParams
    calibration: FloorCalibration
    gl_backend: str
    show_body: bool = True

    def build(self, layout: MarkerLayout, feet: FeetConfig, effects: SyntheticEffects | None, seed: int) -> MujocoCamera:
        """The camera: drawing ``layout`` and ``feet``, with ``effects``, seeded by ``seed``."""
        from nao_lab.vision.intrinsics import CameraIntrinsics

        calibration = self.calibration
        intrinsics = CameraIntrinsics(calibration.camera_matrix, calibration.dist_coeffs, calibration.image_size)
        camera = PinholeCamera(intrinsics, calibration.transform_camera_to_world, name="rendered (MuJoCo)")
        return MujocoCamera(
            self.robot_mjcf, self.params, camera, layout, feet, effects=effects, seed=seed, gl_backend=self.gl_backend, show_body=self.show_body
        )


def frame_render_s(camera: MujocoCamera, renders: int = 2) -> float:
    """How long ``camera`` takes to render a frame here [s]: the fastest of ``renders`` after a
    first (which builds the GL state), of the render model at rest. The fastest is the machine's
    own speed; a busier moment of a trial shows as frames skipped, which the trial reports."""
    import time

    rest = (camera.model.qpos0.copy(), np.zeros(camera.model.nv))
    sole = np.eye(4)
    state = WorldState(0, np.eye(4), sole, sole, "left", physics=rest)
    camera.render(state, 0)
    best_s = math.inf
    for index in range(1, renders + 1):
        began = time.perf_counter()
        camera.render(state, index)
        best_s = min(best_s, time.perf_counter() - began)
    return best_s
