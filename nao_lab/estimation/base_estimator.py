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

A landing foot does not end where the kinematics put it: a step falls short (compliance,
slip), and the camera shows where it did end only a frame period and a delay (50-83 ms with
a 30 fps webcam) after the touchdown. Until then the kinematic prediction is off by the
whole shortfall, and the controller walks the robot by that error for 3-4 ticks of every
step. So the prediction adds the mean, over the side's last ``landing_offset_steps``
landings, of the first sighting less the kinematic prediction (along and across the
predicted sole, so that it turns with the walk; the heading is left to the camera). On the
idealised mock, whose steps fall 15 % short at the touchdown, a 30 s `nao-lab simulate`
tracked 2.0-2.4 mm rms (seeds 0-4) on the kinematic prediction alone, 1.5-1.7 mm with the
learned offset and the settle time below.

Time alignment: an observation counts for the stance foot only if its frame was captured at
least ``landing_settle_s`` after the controller judged that foot landed (a frame from before
shows the foot in the air: the landing is judged a couple of millimetres above the floor, and
the foot touches down within about a control period after; such a frame also spoiled the
learned offset). Joint
readings are the newest; since the stance sole is still, composing its pose with them
extrapolates p_b to the joints' stamp.

A stance sole tipping over its edge: the camera sees a tag's position and heading, not its
tilt, and the kinematics from a flat sole put the torso upright over it. A sideways shove
rolls the physics NAO's stance sole 5-7 degrees over its inner edge, and the flat-sole
estimate of y_b was then 3 cm off. The inertial unit's torso angles (AngleX, AngleY) show the
tilt: given a dead band, the estimate tips the sole about the edge it rests on by the tilt
beyond the kinematics', less the band (a flat sole's compliance and the unit's bias must lie
inside it), up to ``MAX_TIP_RAD``. It is off by default: a unit's bias beyond the band is
taken for a tip. The estimate carries both sole poses: the flat one the camera sees,
which the controller's IK holds, and the tipped one, which p_b and a landing's foothold come
from.

A lost tag: the last pose is held and p_b extrapolated by the kinematics ("extrapolated")
for up to ``hold_s``; after that the estimate is "lost" and the controller falls back to
the time phase θ_d.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from nao_lab.math.rotations import matrix_from_rpy, planar_pose, planar_transform
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.pin import pin

#: A dead band for the tilt [rad]: below it lie a flat sole's compliance (the physics NAO's
#: soles roll 1-2 degrees in a normal step) and a calibrated inertial unit's bias.
TILT_DEADBAND_RAD = math.radians(2.0)
#: The largest tip the estimate follows [rad]. A sole tipped further is a fall, which the
#: safety envelope's tilt limit reports; an estimate that followed it would be thrown across
#: the floor and abort the trial as a tracking error first, hiding the fall.
MAX_TIP_RAD = math.radians(10.0)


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
        transform_tipped_sole_to_world: The stance sole's pose tipped over its edge by the
            tilt the inertial unit sees (4x4); p_b is composed from it. The flat one when
            there is no tip.
    """

    stamp_ns: int
    stance: str
    transform_stance_sole_to_world: np.ndarray
    transform_torso_to_world: np.ndarray
    stance_samples: int
    vision_age_ns: int = 0
    mode: str = "vision"
    transform_tipped_sole_to_world: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.transform_tipped_sole_to_world is None:
            object.__setattr__(self, "transform_tipped_sole_to_world", self.transform_stance_sole_to_world)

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
        tilt_deadband_rad: Torso tilt beyond the kinematics' that is no tipping of the sole
            [rad] (None: the sole is always taken flat). A bias of the inertial unit beyond
            it is taken for a tip: with a 3 degree bias (sigma) on the physics NAO the
            estimate erred by 1-2.6 cm and 6 of 10 pushed walks stopped, against none with
            the sole taken flat. :data:`TILT_DEADBAND_RAD` suits a unit known to 1 degree.
        landing_offset_steps: Landings per side whose offset from the kinematic prediction
            (first sighting less prediction) is averaged into the next prediction (0: the
            kinematic prediction as it is).
        landing_settle_s: Frames captured this soon after a switch are not the new stance
            sole's [s].
    """

    def __init__(
        self,
        model: NaoModel,
        stance: str,
        initial_stance_pose: PlanarPose,
        hold_s: float = 0.2,
        start_ns: int = 0,
        averaging_s: float | None = 0.1,
        tilt_deadband_rad: float | None = None,
        landing_offset_steps: int = 16,
        landing_settle_s: float = 0.02,
    ):
        self.model = model
        self.tilt_deadband_rad = tilt_deadband_rad
        self._outlines = {side: model.sole_outline(side) for side in ("left", "right")}
        self._tipped_transform: np.ndarray | None = None  # the stance sole's, at the last update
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
        self.landing_settle_ns = int(landing_settle_s * 1e9)
        # per side: (along, across) the predicted sole of each recent landing's first sighting
        # less its kinematic prediction [m]
        self._landing_offsets_m = {side: collections.deque(maxlen=landing_offset_steps) for side in ("left", "right")}
        self._kinematic_seed: PlanarPose | None = None  # the current stance's, until its first sighting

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
        self._landed_ns = (self._last_stamp_ns if stamp_ns is None else int(stamp_ns)) + self.landing_settle_ns
        self._kinematic_seed = None
        if self._last_joints is not None:
            old = self._tipped_transform
            landing = (
                old
                @ np.linalg.inv(self.model.transform_sole_to_torso(self._stance, self._last_joints))
                @ self.model.transform_sole_to_torso(new_stance, self._last_joints)
            )
            self._kinematic_seed = PlanarPose(*planar_pose(landing))
            self._seed = self._predicted_landing(new_stance, self._kinematic_seed)
        self._stance = new_stance
        self._sightings.clear()
        self._count = 0

    def _predicted_landing(self, side: str, kinematic: PlanarPose) -> PlanarPose:
        """The kinematic landing pose of ``side`` plus its recent landings' mean offset."""
        offsets = self._landing_offsets_m[side]
        if not offsets:
            return kinematic
        along_m, across_m = np.mean(np.array(offsets), axis=0)
        c, s = math.cos(kinematic.yaw_rad), math.sin(kinematic.yaw_rad)
        return PlanarPose(kinematic.x_m + c * along_m - s * across_m, kinematic.y_m + s * along_m + c * across_m, kinematic.yaw_rad)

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
        if self._kinematic_seed is not None:
            # the first sighting since the landing: how far off the kinematics put this foot
            k = self._kinematic_seed
            dx, dy = o.x_m - k.x_m, o.y_m - k.y_m
            c, s = math.cos(k.yaw_rad), math.sin(k.yaw_rad)
            self._landing_offsets_m[self._stance].append((c * dx + s * dy, c * dy - s * dx))
            self._kinematic_seed = None
        self._last_seen_ns = max(self._last_seen_ns, captured_ns)
        self._seen_since_update = True
        return True

    def update(
        self,
        stamp_ns: int,
        joint_positions_rad: np.ndarray,
        stance_observation: PlanarPose | None = None,
        observation_stamp_ns: int | None = None,
        torso_angles_rad: tuple[float, float] | None = None,
    ) -> BaseEstimate:
        """Estimate p_b from the joints and the sightings so far (``stance_observation``, if
        given, is folded in first, see :meth:`observe`).

        Args:
            stamp_ns: Stamp of the joint reading [ns].
            joint_positions_rad: Measured joint angles, JOINT_NAMES order.
            stance_observation: The stance sole's observed pose, if any.
            observation_stamp_ns: Capture time of the observation's frame [ns]; the joint
                stamp when omitted.
            torso_angles_rad: The inertial unit's (AngleX, AngleY) at the joint reading
                [rad]; None: the stance sole is taken flat.
        """
        self._last_stamp_ns = int(stamp_ns)
        self._last_joints = np.array(joint_positions_rad, dtype=float)
        if stance_observation is not None:
            self.observe(stance_observation, stamp_ns if observation_stamp_ns is None else observation_stamp_ns)
        seen, self._seen_since_update = self._seen_since_update, False
        age_ns = max(0, int(stamp_ns) - self._last_seen_ns)
        mode = "vision" if seen else ("extrapolated" if age_ns <= self.hold_ns else "lost")
        stance_transform = self.stance_pose().transform()
        self._tipped_transform = self._tipped(stance_transform, torso_angles_rad)
        torso = self.model.transform_torso_to_world_from_stance(self._stance, self._tipped_transform, self._last_joints)
        return BaseEstimate(stamp_ns, self._stance, stance_transform, torso, self._count, age_ns, mode, self._tipped_transform)

    def _tipped(self, stance_transform: np.ndarray, torso_angles_rad: tuple[float, float] | None) -> np.ndarray:
        """The stance sole tipped over its edge by the tilt the inertial unit sees beyond the kinematics."""
        band = self.tilt_deadband_rad
        if band is None or torso_angles_rad is None or self._last_joints is None:
            return stance_transform
        rotation_kinematic = self.model.transform_torso_to_world_from_stance(self._stance, stance_transform, self._last_joints)[:3, :3]
        # the inertial unit gives the torso's up direction (its angles' yaw is arbitrary); the
        # tilt is the rotation about a horizontal axis that turns the kinematic up into it
        roll, pitch = float(torso_angles_rad[0]), float(torso_angles_rad[1])
        up_measured_in_torso = matrix_from_rpy(roll, pitch, 0.0)[2]
        up_kinematic_in_world = rotation_kinematic @ up_measured_in_torso  # what W's up would be
        axis = np.cross(up_kinematic_in_world, (0.0, 0.0, 1.0))
        tilt = axis / max(float(np.linalg.norm(axis)), 1e-300) * math.atan2(float(np.linalg.norm(axis)), float(up_kinematic_in_world[2]))
        angle = float(np.linalg.norm(tilt))
        if angle <= band:
            return stance_transform
        rotation = pin.exp3(tilt * min(angle - band, MAX_TIP_RAD) / angle)
        outline = self._outlines[self._stance]
        corners = (stance_transform @ np.column_stack([outline, np.zeros(len(outline)), np.ones(len(outline))]).T)[:3].T
        heights = (corners @ rotation.T)[:, 2]
        pivot = corners[heights <= heights.min() + 1e-6].mean(axis=0)  # the edge it rests on
        tipped = np.eye(4)
        tipped[:3, :3] = rotation
        tipped[:3, 3] = pivot - rotation @ pivot
        return tipped @ stance_transform
