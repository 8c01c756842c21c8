"""Simple world-state providers for the synthetic camera: a still scene and a scripted walk.

They are scenes, not robots: they place the soles where you say, so that the vision stack can
be run, demonstrated and tested without a robot model. A simulated robot (the kinematic mock)
provides the same :class:`~nao_lab.world.WorldStateProvider` interface.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nao_lab.world import WorldState

if TYPE_CHECKING:
    from nao_lab.vision.camera_model import PinholeCamera
    from nao_lab.vision.feet import FeetConfig
    from nao_lab.vision.layout import MarkerLayout

#: Height of NAO's torso frame above a flat sole in the zero pose [m] (85 + 100 + 102.9 + 45.19 mm).
TORSO_HEIGHT_ABOVE_SOLE_M = 0.33309


def sole_transform(x_m: float, y_m: float, yaw_rad: float = 0.0, z_m: float = 0.0) -> np.ndarray:
    """4x4 pose of a flat sole (z up) at (x, y, z) [m] with heading ``yaw_rad`` [rad]."""
    cos_yaw, sin_yaw = math.cos(yaw_rad), math.sin(yaw_rad)
    transform = np.eye(4)
    transform[:2, :2] = [[cos_yaw, -sin_yaw], [sin_yaw, cos_yaw]]
    transform[:3, 3] = (x_m, y_m, z_m)
    return transform


def world_state_from_soles(left: tuple[float, ...], right: tuple[float, ...], stamp_ns: int = 0, stance: str = "left") -> WorldState:
    """A world state from sole poses (x, y, yaw[, z]); the torso sits above their midpoint.

    Args:
        left: (x [m], y [m], yaw [rad][, z [m]]) of the left sole.
        right: Same for the right sole.
        stamp_ns: Time of the state [ns].
        stance: "left" or "right".
    """
    transform_left = sole_transform(*left)
    transform_right = sole_transform(*right)
    torso = np.eye(4)
    torso[:3, 3] = 0.5 * (transform_left[:3, 3] + transform_right[:3, 3])
    torso[2, 3] += TORSO_HEIGHT_ABOVE_SOLE_M
    mean_yaw = math.atan2(math.sin(left[2]) + math.sin(right[2]), math.cos(left[2]) + math.cos(right[2]))
    torso[:3, :3] = sole_transform(0.0, 0.0, mean_yaw)[:3, :3]
    return WorldState(int(stamp_ns), torso, transform_left, transform_right, stance)


class StaticWorld:
    """A world state that never changes (a still scene).

    Args:
        state: The state to report.
    """

    def __init__(self, state: WorldState):
        self._state = state

    def world_state(self) -> WorldState:
        """The fixed state."""
        return self._state


@dataclass(frozen=True)
class ScriptedWalk:
    """Feet stepping along X_W, flat in stance, lifted in swing; a function of a clock.

    Attributes:
        clock_ns: Time source [ns].
        start_x_m: Where both soles start [m].
        step_length_m: Advance of the base per step [m]; the swing foot moves twice that.
        step_duration_s: Duration of one step [s].
        half_width_m: Lateral distance of each sole from the path [m].
        swing_height_m: Peak lift of the swing sole [m].
        yaw_amplitude_rad: Amplitude of a slow heading wobble of the soles [rad].
    """

    clock_ns: Callable[[], int]
    start_x_m: float = -0.05
    step_length_m: float = 0.03
    step_duration_s: float = 0.75
    half_width_m: float = 0.05
    swing_height_m: float = 0.02
    yaw_amplitude_rad: float = 0.05

    def world_state(self) -> WorldState:
        """The soles at the clock's current time; the right foot swings first."""
        stamp_ns = int(self.clock_ns())
        time_s = max(stamp_ns, 0) * 1e-9
        step = int(time_s // self.step_duration_s)
        phase = time_s / self.step_duration_s - step
        stance_x = self.start_x_m + step * self.step_length_m
        swing_from = max(self.start_x_m + (step - 1) * self.step_length_m, self.start_x_m)
        swing_to = self.start_x_m + (step + 1) * self.step_length_m
        # Smooth horizontal profile (zero speed at lift-off and touch-down).
        blend = 0.5 - 0.5 * math.cos(math.pi * phase)
        swing_x = swing_from + blend * (swing_to - swing_from)
        swing_z = self.swing_height_m * math.sin(math.pi * phase)
        swing_side = "right" if step % 2 == 0 else "left"
        yaw = self.yaw_amplitude_rad * math.sin(2 * math.pi * time_s / (4 * self.step_duration_s))
        stance_pose = (stance_x, 0.0, yaw, 0.0)
        swing_pose = (swing_x, 0.0, -yaw, swing_z)
        left, right = (swing_pose, stance_pose) if swing_side == "left" else (stance_pose, swing_pose)
        left = (left[0], self.half_width_m, left[2], left[3])
        right = (right[0], -self.half_width_m, right[2], right[3])
        return world_state_from_soles(left, right, stamp_ns, "left" if swing_side == "right" else "right")


#: The set-ups the vision stack is validated on (tests/vision and tools/sweep_vision_scenes.py):
#: camera height, distance beside the path, field of view, lens distortion, marker and foot tag
#: sizes, tag height. Outside them, re-check with the sweep.
SETUP_RANGES: dict[str, tuple[float, float]] = {
    "camera_height_m": (1.2, 1.8),
    "camera_offset_from_path_m": (0.4, 0.9),
    "hfov_deg": (65.0, 90.0),
    "k1": (-0.15, 0.15),
    "k2": (-0.2, 0.2),
    "marker_size_m": (0.08, 0.15),
    "foot_tag_size_m": (0.05, 0.08),
    "foot_tag_height_m": (0.02, 0.06),
}


def random_setup(rng: np.random.Generator) -> tuple[PinholeCamera, MarkerLayout, FeetConfig, WorldState]:
    """A random lab set-up within :data:`SETUP_RANGES`, with both feet flat on the path.

    The camera stands beside the path (either side) and looks at it obliquely; up to ten floor
    markers are scattered 0.3-0.5 m either side of the path at random yaw, and those fully in
    view are kept.

    Returns:
        (camera, layout, feet, world state).
    """
    from nao_lab.vision.camera_model import PinholeCamera, look_at
    from nao_lab.vision.feet import FeetConfig, FootTag
    from nao_lab.vision.intrinsics import CameraIntrinsics
    from nao_lab.vision.layout import FloorMarker, MarkerLayout

    def draw(name: str) -> float:
        low, high = SETUP_RANGES[name]
        return float(rng.uniform(low, high))

    intrinsics = CameraIntrinsics.from_hfov((1920, 1080), draw("hfov_deg"), [draw("k1"), draw("k2"), 0.0, 0.0, 0.0])
    side = float(rng.choice([-1.0, 1.0]))
    position = np.array([rng.uniform(0.3, 0.9), side * draw("camera_offset_from_path_m"), draw("camera_height_m")])
    target = np.array([rng.uniform(0.4, 0.8), -side * rng.uniform(0.0, 0.3), 0.0])
    camera = PinholeCamera(intrinsics, look_at(position, target), name="random set-up")
    width, height = intrinsics.image_size
    markers: list[FloorMarker] = []
    for x in np.linspace(-0.3, 1.5, 5):
        for marker_side in (-1.0, 1.0):
            center = (float(x + rng.uniform(-0.1, 0.1)), float(marker_side * rng.uniform(0.3, 0.5)))
            marker = FloorMarker(len(markers), draw("marker_size_m"), center, float(rng.uniform(-math.pi, math.pi)))
            pixels = camera.project(marker.corners_in_world())
            if np.all((pixels > 5) & (pixels < [width - 6, height - 6])):
                markers.append(marker)
    tag_size, tag_height = draw("foot_tag_size_m"), draw("foot_tag_height_m")
    feet = FeetConfig(
        FootTag("left", 40, tag_size, (float(rng.uniform(0.0, 0.04)), 0.0), tag_height, float(rng.uniform(-0.3, 0.3))),
        FootTag("right", 41, tag_size, (float(rng.uniform(0.0, 0.04)), 0.0), tag_height, float(rng.uniform(-0.3, 0.3))),
    )
    # Soles 0.11 m apart with headings within 0.1 rad: the 0.155 x 0.09 m feet never overlap.
    x = float(rng.uniform(-0.1, 1.3))
    state = world_state_from_soles((x, 0.055, float(rng.uniform(-0.1, 0.1))), (x + float(rng.uniform(-0.1, 0.1)), -0.055, float(rng.uniform(-0.1, 0.1))))
    return camera, MarkerLayout("tag36h11", tuple(markers), source="random set-up"), feet, state
