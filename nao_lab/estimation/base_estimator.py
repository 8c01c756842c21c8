"""The base position estimate of the paper's Section V.

p_b = (stance sole pose in the world, from vision) composed with the forward kinematics
from the stance sole to the torso at the measured joint angles.

The stance sole's pose is the mean of its recent sightings since it landed: those of the
last ``averaging_s`` before the newest one. A real stance foot is not still: NAO's feet slide
back while they bear the robot (most of a step's shortfall accrues so), and a mean over the
whole stance would lag that slide by half a step. A short window trades a lag of
``averaging_s / 2`` against the frame-to-frame noise. Right after a switch, before the camera
has seen the new stance foot, the pose predicted by the kinematics (old stance pose plus the
legs' FK) stands in.

Time alignment: an observation counts for the stance foot only if its frame was captured
after that foot landed (a frame from before the landing shows the foot in the air). Joint
readings are the newest; since the stance sole is still, composing its pose with them
extrapolates p_b to the joints' stamp.

A lost tag: the last pose is held and p_b extrapolated by the kinematics ("extrapolated")
for up to ``hold_s``; after that the estimate is "lost" and the controller falls back to
the time phase θ_d.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from nao_lab.math.rotations import planar_pose, planar_transform
from nao_lab.model.nao_model import NaoModel


@dataclass(frozen=True)
class PlanarPose:
    """A sole's pose on the floor in the world frame.

    Attributes:
        x_m: Position along X_W [m].
        y_m: Position along Y_W [m].
        yaw_rad: Heading from X_W [rad].
    """

    x_m: float
    y_m: float
    yaw_rad: float

    def transform(self) -> np.ndarray:
        """4x4 pose (z = 0, flat)."""
        return planar_transform(self.x_m, self.y_m, self.yaw_rad)


@dataclass(frozen=True)
class BaseEstimate:
    """The estimator's output at one instant.

    Attributes:
        stamp_ns: Stamp of the data it derives from [ns].
        stance: Stance side the estimate assumes.
        transform_stance_sole_to_world: Estimated stance sole pose (4x4).
        transform_torso_to_world: Estimated torso pose (4x4); p_b is its translation.
        stance_samples: Observations averaged into the stance pose (0: kinematic prediction).
        vision_age_ns: Time since the stance foot was last seen (or landed) [ns].
        mode: "vision" (seen in this update), "extrapolated" (held, within the hold time)
            or "lost".
    """

    stamp_ns: int
    stance: str
    transform_stance_sole_to_world: np.ndarray
    transform_torso_to_world: np.ndarray
    stance_samples: int
    vision_age_ns: int = 0
    mode: str = "vision"

    @property
    def usable(self) -> bool:
        """Whether the controller may close the loop on this estimate."""
        return self.mode != "lost"

    @property
    def position_base_in_world(self) -> np.ndarray:
        """p_b = (x_b, y_b, z_b) [m]."""
        return self.transform_torso_to_world[:3, 3]


class BaseEstimator:
    """Stance-sole pose averaging and FK composition.

    Args:
        model: Robot model (uses its own pinocchio data: give it its own model).
        stance: Initial stance side.
        initial_stance_pose: Where the stance sole starts (the start mark on the floor).
        hold_s: How long a lost stance tag is held before the estimate is "lost" [s].
        start_ns: Time the initial pose is valid from [ns].
        averaging_s: Sightings this much older than the newest are left out of the mean [s]
            (None: every sighting since the landing, for a foot known not to slide).
    """

    def __init__(
        self, model: NaoModel, stance: str, initial_stance_pose: PlanarPose, hold_s: float = 0.2, start_ns: int = 0, averaging_s: float | None = 0.1,
    ):  # fmt: skip
        self.model = model
        self.hold_ns = int(hold_s * 1e9)
        self.averaging_ns = None if averaging_s is None else int(averaging_s * 1e9)
        self._stance = stance
        self._seed = initial_stance_pose
        self._sightings: collections.deque[tuple[int, float, float, float, float]] = collections.deque()  # stamp, x, y, cos, sin
        self._count = 0
        self._last_joints: np.ndarray | None = None
        self._landed_ns = int(start_ns)
        self._last_seen_ns = int(start_ns)
        self._last_stamp_ns = int(start_ns)
        self._seen_since_update = False

    @property
    def stance(self) -> str:
        """Stance side of the current estimate."""
        return self._stance

    def restart(self, stamp_ns: int) -> None:
        """Start counting the vision age from ``stamp_ns`` (the trial's start)."""
        self._landed_ns = self._last_seen_ns = self._last_stamp_ns = int(stamp_ns)

    def stance_pose(self) -> PlanarPose:
        """The current estimate of the stance sole pose."""
        if not self._sightings:
            return self._seed
        x, y, c, s = np.mean(np.array(self._sightings)[:, 1:], axis=0)
        return PlanarPose(float(x), float(y), math.atan2(s, c))

    def switch_stance(self, new_stance: str, stamp_ns: int | None = None) -> None:
        """The other foot landed (at ``stamp_ns``, default the last update): seed its pose
        from the kinematics and restart the mean."""
        if new_stance == self._stance:
            return
        # the kinematic seed is no sighting: the vision age runs on from the last real one
        self._landed_ns = self._last_stamp_ns if stamp_ns is None else int(stamp_ns)
        if self._last_joints is not None:
            old = self.stance_pose().transform()
            landing = old @ np.linalg.inv(self.model.transform_sole_to_torso(self._stance, self._last_joints)) @ self.model.transform_sole_to_torso(new_stance, self._last_joints)
            self._seed = PlanarPose(*planar_pose(landing))
        self._stance = new_stance
        self._sightings.clear()
        self._count = 0

    def observe(self, stance_observation: PlanarPose, observation_stamp_ns: int) -> bool:
        """Fold in one sighting of the stance sole (a frame's), unless it predates the landing.

        Args:
            stance_observation: The stance sole's observed pose.
            observation_stamp_ns: Capture time of the observation's frame [ns].

        Returns:
            Whether it was used (a frame captured before the stance foot landed shows the
            foot in the air, or the other one: it is not the stance sole's pose).
        """
        captured_ns = int(observation_stamp_ns)
        if captured_ns < self._landed_ns:
            return False
        o = stance_observation
        self._sightings.append((captured_ns, o.x_m, o.y_m, math.cos(o.yaw_rad), math.sin(o.yaw_rad)))
        newest_ns = max(stamp for stamp, *_ in self._sightings)
        while self.averaging_ns is not None and self._sightings and self._sightings[0][0] < newest_ns - self.averaging_ns:
            self._sightings.popleft()
        self._count += 1
        self._last_seen_ns = max(self._last_seen_ns, captured_ns)
        self._seen_since_update = True
        return True

    def update(
        self,
        stamp_ns: int,
        joint_positions_rad: np.ndarray,
        stance_observation: PlanarPose | None = None,
        observation_stamp_ns: int | None = None,
    ) -> BaseEstimate:
        """Estimate p_b from the joints and the sightings so far (``stance_observation``, if
        given, is folded in first, see :meth:`observe`).

        Args:
            stamp_ns: Stamp of the joint reading [ns].
            joint_positions_rad: Measured joint angles, JOINT_NAMES order.
            stance_observation: The stance sole's observed pose, if any.
            observation_stamp_ns: Capture time of the observation's frame [ns]; the joint
                stamp when omitted.
        """
        self._last_stamp_ns = int(stamp_ns)
        self._last_joints = np.array(joint_positions_rad, dtype=float)
        if stance_observation is not None:
            self.observe(stance_observation, stamp_ns if observation_stamp_ns is None else observation_stamp_ns)
        seen, self._seen_since_update = self._seen_since_update, False
        age_ns = max(0, int(stamp_ns) - self._last_seen_ns)
        mode = "vision" if seen else ("extrapolated" if age_ns <= self.hold_ns else "lost")
        stance_transform = self.stance_pose().transform()
        torso = self.model.transform_torso_to_world_from_stance(self._stance, stance_transform, self._last_joints)
        return BaseEstimate(stamp_ns, self._stance, stance_transform, torso, self._count, age_ns, mode)
