"""The kinematic mock's support: which sole bears the robot, where it rests, and how the
support passes from one sole to the other.

A kinematic robot has no contact forces to tell it which foot carries it, so this state
machine decides, from the true joints alone, what the floor does to the soles:

- walking, one sole is pinned to the floor (the stance) and the other swings from the pose the
  joints give it; a swing sole that comes down to the floor lands and takes the load at once
  (a walking gait's double support is an instant: the old stance foot lifts straight away);
- a foot lands as it comes down, a little tilted: over its touchdown it settles flat and slips
  (x, y, yaw), and during its stance it slides back by its drawn shortfall of the torso's
  forward motion over it (the ideal robot: the whole shortfall and slip as one jump at the
  landing, no tilt);
- standing on both feet (from the start, once both soles rest past a landing's touchdown, or
  when a foot is set down while the weight stays over the other), the floor holds both soles
  where they are; the stance is then the sole bearing clearly more of the weight, and a foot
  that lifts swings off while the other bears the robot where it stood;
- toppling (:class:`~nao_lab.robot.topple.Topple`) turns the stance sole about one of its
  edges: nothing lands, switches or slips meanwhile.

The mock (:mod:`nao_lab.robot.kinematic_mock`) owns the joints and the clock; it calls
:meth:`MockSupport.step` after each servo substep and :meth:`MockSupport.choose_stance` once it
has advanced, and reads the bodies' world poses from :meth:`MockSupport.bodies`. Every draw
comes from the mock's one random generator, so one seed is one robot and one walk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.errors import NaoLabError
from nao_lab.math.rotations import planar_pose, planar_transform, rigid_inverse
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel, se3_from_matrix
from nao_lab.model.pin import pin
from nao_lab.robot.mock_disturbances import MockDisturbances
from nao_lab.robot.topple import Topple


@dataclass(frozen=True)
class Landing:
    """A support switch: the ``side`` sole landed and now bears the robot.

    Attributes:
        stamp_ns: When it landed [ns].
        side: The foot that landed.
        x_m, y_m, yaw_rad: Its true pose on the floor at touchdown (the ideal robot's:
            after its shortfall and slip; otherwise those come during the stance).
        shortfall: Fraction of the torso's forward motion over this foot that the foot
            slides back during this stance [-] (0 for the ideal robot, whose shortfall is
            in the landing pose).
    """

    stamp_ns: int
    side: str
    x_m: float
    y_m: float
    yaw_rad: float
    shortfall: float = 0.0


class MockSupport:
    """The support state of the kinematic mock: the stance sole, the other sole, the slip.

    Args:
        model: The mock's own (true) model; its kinematics are evaluated at the joints given.
        disturbances: The mock's disturbances (the landing slip, the shortfall, the touchdown).
        rng: The mock's random generator (shared: the order of its draws is the robot's).
        joints_rad: The true joint angles now, JOINT_NAMES order [rad].
        stance: Initial stance side.
        transform_stance_sole_to_world: Initial pose of the stance sole (on the floor).
        substep_s: The mock's integration substep [s] (the shortest touchdown).
        contact_height_m: A descending swing sole this close to the floor lands; a sole this
            close to it rests on it [m].
        lift_height_m: A swing sole must rise this high before it can land again; a sole held
            on the floor is released when, by the joints, it would be this far off it [m].
        double_support: Both soles start on the floor, held there (the robot leans on the
            other sole until it touches); otherwise the robot stands on the stance sole (on
            the other if the stance leg is the shorter one) until its first landing.
        support_switch_share: Standing on both feet, the other sole becomes the stance once
            it bears more than this share of the weight [-].
        set_down_share: A foot that comes down bearing less than this share of the weight is
            set down and held, not a landing [-].

    Attributes:
        stance: The side of the sole bearing the robot (the pinned one).
        landings: Every landing so far (a foot set down is none).
        topple: The toppling about an edge of the stance sole (none unless :meth:`tip_over`).
    """

    def __init__(
        self,
        model: NaoModel,
        disturbances: MockDisturbances,
        rng: np.random.Generator,
        joints_rad: np.ndarray,
        stance: str,
        transform_stance_sole_to_world: np.ndarray,
        *,
        substep_s: float,
        contact_height_m: float,
        lift_height_m: float,
        double_support: bool,
        support_switch_share: float,
        set_down_share: float,
    ):
        if not 0.5 <= support_switch_share < 1.0:
            raise NaoLabError(f"support_switch_share must be in [0.5, 1), got {support_switch_share}")
        if not 0.0 <= set_down_share < 0.5:
            raise NaoLabError(f"set_down_share must be in [0, 0.5), got {set_down_share}")
        self.model = model
        self.disturbances = d = disturbances
        self._rng = rng
        self.contact_height_m = contact_height_m
        self.lift_height_m = lift_height_m
        self.support_switch_share = support_switch_share
        self.set_down_share = set_down_share
        self.stance = stance
        # the stance sole's pose is where it rests flat on the floor composed with what is
        # left of its tilt at touchdown (identity once settled)
        self._stance_floor_pose = planar_transform(*planar_pose(transform_stance_sole_to_world))
        self._stance_tilt = np.eye(4)
        self._touchdown_tilt = pin.Motion.Zero()  # the tilt at touchdown, as a twist
        self._touchdown_slip = np.zeros(3)  # x, y, yaw still to slip [m, m, rad]
        self._touchdown_left_s = 0.0
        self._touchdown_s = max(d.touchdown_s, substep_s)  # 0: all in the first substep
        # toppling (tip_over): a rotation of the whole robot about an edge of the stance sole
        self.topple = Topple()
        # standing on both feet: the other sole's pose, held on the floor (None: it swings, or
        # merely touches the floor while walking)
        self._held_pose: np.ndarray | None = None
        self._stance_shortfall = self._draw_shortfall()
        _, transform_swing_sole_to_world = self._sole_transforms(joints_rad)
        if double_support:
            self._stance_tilt = self._lean_onto_other_sole(transform_swing_sole_to_world)
            self._held_pose = self._sole_transforms(joints_rad)[1]
        elif transform_swing_sole_to_world[2, 3] < 0.0 and not d.ideal:
            # legs not quite as long as the table says: the robot stands on the longer one
            self.stance = OTHER_SIDE[stance]
            self._stance_floor_pose = planar_transform(*planar_pose(transform_swing_sole_to_world))
        self._torso_x_over_stance_m = self._torso_x_over_stance(joints_rad)
        self._landed_ns: int | None = None
        self._lifted = False
        self.landings: list[Landing] = []

    # ------------------------------------------------------------------ state
    @property
    def stance_pose(self) -> np.ndarray:
        """4x4 true pose of the stance sole in the world."""
        pose = self._stance_floor_pose @ self._stance_tilt
        return pose if self.topple.angle_rad == 0.0 else pose @ self.topple.transform()

    @property
    def on_both_feet(self) -> bool:
        """Whether the floor holds both soles (the other one too, where it rests)."""
        return self._held_pose is not None

    @property
    def tipping(self) -> bool:
        """Whether the robot is toppling or lies toppled."""
        return self.topple.active

    @property
    def stance_shortfall(self) -> float:
        """Fraction of the torso's forward motion over the stance foot that it slides back
        during this stance [-] (0 for the ideal robot)."""
        return self._stance_shortfall

    def settled_stance_pose(self) -> np.ndarray:
        """4x4 pose of the stance sole in the world once its touchdown has settled (its slip
        done, rolled flat); the pose now when it is not settling."""
        if self._touchdown_left_s == 0.0 or self.tipping:
            return self.stance_pose
        x, y, yaw = planar_pose(self._stance_floor_pose)
        dx, dy, dyaw = self._touchdown_slip
        return planar_transform(x + dx, y + dy, yaw + dyaw)

    def bodies(self, joints_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(torso, stance sole, other sole) 4x4 world poses at the true joints ``joints_rad``,
        and the share of the weight the other sole bears [-].

        Standing on both feet, the torso stands between the poses each held sole implies,
        weighted by the weight each bears.
        """
        transform_stance_sole_to_torso, other_pose = self._sole_transforms(joints_rad)
        stance_pose = self.stance_pose
        torso = stance_pose @ rigid_inverse(transform_stance_sole_to_torso)
        if self.tipping:
            return torso, stance_pose, other_pose, 0.0
        if self._held_pose is None:
            on_floor = abs(other_pose[2, 3]) <= self.contact_height_m
            share = self._other_share(transform_stance_sole_to_torso, other_pose) if on_floor else 0.0
            return torso, stance_pose, other_pose, share
        held = self._held_pose
        share = self._other_share(transform_stance_sole_to_torso, held)
        transform_other_sole_to_torso = rigid_inverse(torso) @ other_pose
        torso_from_other = held @ rigid_inverse(transform_other_sole_to_torso)
        between = pin.log6(se3_from_matrix(rigid_inverse(torso) @ torso_from_other))
        return torso @ pin.exp6(between * share).homogeneous, stance_pose, held.copy(), share

    # ------------------------------------------------------------------ stepping
    def step(self, dt_s: float, joints_rad: np.ndarray, time_ns: int) -> None:
        """One substep of ``dt_s`` [s] starting at ``time_ns`` [ns], the joints already moved
        to ``joints_rad``: a swing sole that reaches the floor lands, is set down or comes to
        rest; a stance sole settles and slips; a toppling robot turns on."""
        if self.tipping:
            # toppling about the stance sole's edge, or lying: nothing lands, switches or slips
            self.topple.advance(dt_s)
            return
        transform_stance_sole_to_torso, transform_swing_sole_to_world = self._sole_transforms(joints_rad)
        if self._held_pose is not None:
            self._stand_on_both(transform_swing_sole_to_world, joints_rad)
            return
        height = transform_swing_sole_to_world[2, 3]
        if height > self.lift_height_m:
            self._lifted = True
        elif (self._lifted and height <= self.contact_height_m) or (height < -self.contact_height_m and not self.disturbances.ideal):
            # a swing foot lands when it reaches the floor; legs not as long as the model says
            # can push one through it unlifted, and then it bears the robot at once; a foot
            # put down with the weight kept over the other is only set down
            if self._lifted and self._other_share(transform_stance_sole_to_torso, transform_swing_sole_to_world) < self.set_down_share:
                self._finish_touchdown()
                self._held_pose = planar_transform(*planar_pose(transform_swing_sole_to_world))
                self._lifted = False
            else:
                self._land(OTHER_SIDE[self.stance], transform_swing_sole_to_world, joints_rad, time_ns)
            return
        if abs(height) <= self.contact_height_m:
            if self._landed_ns is not None and self._touchdown_left_s == 0.0 and time_ns - self._landed_ns >= self._touchdown_s * 1e9:
                # both feet on the floor past a landing's touchdown: the robot stands on both,
                # the other sole flat on the floor where it rests
                self._held_pose = planar_transform(*planar_pose(transform_swing_sole_to_world))
                return
        elif self._touchdown_left_s == 0.0 and not _is_identity(self._stance_tilt):
            # the other foot is off the floor: the stance sole the robot leaned on rolls flat
            self._settle_stance_tilt()
        if not self.disturbances.ideal:
            self._slip(dt_s, transform_stance_sole_to_torso)

    def choose_stance(self, joints_rad: np.ndarray) -> None:
        """Standing on both feet, make the stance the foot bearing clearly more (which one it
        is moves nothing, so the mock asks once per advance, not every substep)."""
        if self._held_pose is None or self.tipping:
            return
        transform_stance_sole_to_torso, _ = self._sole_transforms(joints_rad)
        if self._other_share(transform_stance_sole_to_torso, self._held_pose) > self.support_switch_share:
            self._switch_stance(self.stance_pose, joints_rad)

    def tip_over(self, rate_rad_s: float, axis: str) -> None:
        """Topple from now on about an edge of the stance sole (see :meth:`Topple.start`);
        the other foot goes with the body.

        Raises:
            NaoLabError: ``axis`` is neither "pitch" nor "roll".
        """
        # the toppling so far becomes part of the stance sole's pose; the new edge is its own
        tilt = self._stance_tilt @ self.topple.transform()
        self.topple.start(rate_rad_s, axis, self.model.sole_outline(self.stance), self.stance)  # (refuses a bad axis first)
        self._stance_tilt = tilt
        self._held_pose = None

    def get_up(self) -> None:
        """A toppled robot is set back on its stance sole, where it was."""
        self.topple.reset()

    # ------------------------------------------------------------------ the state machine
    def _stand_on_both(self, transform_other_sole_to_world: np.ndarray, joints_rad: np.ndarray) -> None:
        """A substep standing on both feet: both soles held (nothing slips), until one lifts.

        ``transform_other_sole_to_world`` is where the joints put the other sole, seen from
        the stance sole; its height tells which foot lifts.
        """
        height = transform_other_sole_to_world[2, 3] - self._held_pose[2, 3]
        if height > self.lift_height_m:
            # the other foot lifts off and swings; the stance foot bears the robot
            self._held_pose = None
            self._lifted = True
        elif height < -self.lift_height_m:
            # seen from the stance foot the other sinks: the stance foot lifts off
            self._switch_stance(None, joints_rad)
            self._lifted = True

    def _finish_touchdown(self) -> None:
        """Settle what is left of the stance sole's touchdown (or lean) at once: standing on
        both feet, the soles stay as they are."""
        if self._touchdown_left_s == 0.0:
            return
        x, y, yaw = planar_pose(self._stance_floor_pose)
        dx, dy, dyaw = self._touchdown_slip
        self._stance_floor_pose = planar_transform(x + dx, y + dy, yaw + dyaw)
        self._stance_tilt = np.eye(4)
        self._touchdown_slip = np.zeros(3)
        self._touchdown_left_s = 0.0

    def _switch_stance(self, hold: np.ndarray | None, joints_rad: np.ndarray) -> None:
        """The held sole becomes the stance where it is held; the old stance sole is held at
        ``hold``, or swings (None)."""
        held = self._held_pose
        self.stance = OTHER_SIDE[self.stance]
        self._stance_floor_pose = planar_transform(*planar_pose(held))
        self._stance_tilt = rigid_inverse(self._stance_floor_pose) @ held
        self._touchdown_slip = np.zeros(3)
        self._touchdown_left_s = 0.0
        self._held_pose = None if hold is None else hold.copy()
        self._torso_x_over_stance_m = self._torso_x_over_stance(joints_rad)

    def _other_share(self, transform_stance_sole_to_torso: np.ndarray, transform_other_sole_to_world: np.ndarray) -> float:
        """The share of the weight the other sole bears in double support [-]: where the
        centre of mass projects on the floor between the two soles, 0 over the stance sole,
        1 over the other. Call it right after :meth:`_sole_transforms`, whose kinematics
        (the torso at the origin) it reuses."""
        com_in_torso = pin.centerOfMass(self.model.model, self.model.data, pin.KinematicLevel.POSITION, False)
        stance_pose = self.stance_pose
        transform_torso_to_world = stance_pose @ rigid_inverse(transform_stance_sole_to_torso)
        com = transform_torso_to_world[:3, :3] @ com_in_torso + transform_torso_to_world[:3, 3]
        stance_xy, other_xy = stance_pose[:2, 3], transform_other_sole_to_world[:2, 3]
        between = other_xy - stance_xy
        length2 = float(between @ between)
        if length2 < 1e-12:
            return 0.5
        return float(np.clip((com[:2] - stance_xy) @ between / length2, 0.0, 1.0))

    def _settle_stance_tilt(self) -> None:
        """Roll the stance sole flat over the touchdown time, as a landing foot settles."""
        if self.disturbances.ideal:
            self._stance_tilt = np.eye(4)
            return
        self._touchdown_tilt = pin.log6(se3_from_matrix(self._stance_tilt))
        self._touchdown_slip = np.zeros(3)
        self._touchdown_left_s = self._touchdown_s

    def _lean_onto_other_sole(self, transform_other_sole_to_world: np.ndarray) -> np.ndarray:
        """The stance sole's tilt that brings the other sole's origin onto the floor: a roll
        about the stance sole's x axis, the body leaning toward its shorter leg."""
        other = np.linalg.inv(self._stance_floor_pose) @ transform_other_sole_to_world
        lateral_m, height_m = other[1, 3], other[2, 3]
        tilt = np.eye(4)
        if abs(lateral_m) > 1e-6:
            tilt[:3, :3] = pin.utils.rotate("x", math.atan(-height_m / lateral_m))
        return tilt

    def _sole_transforms(self, joints_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(4x4 stance sole pose in the torso frame, 4x4 swing sole pose in the world) at the
        true joints."""
        swing_sole = self.model.transform_sole_to_torso(OTHER_SIDE[self.stance], joints_rad)
        stance_sole = self.model.frame_transform(SOLE_FRAMES[self.stance])  # same FK pass
        return stance_sole, self.stance_pose @ rigid_inverse(stance_sole) @ swing_sole

    def _slip(self, dt_s: float, transform_stance_sole_to_torso: np.ndarray) -> None:
        """Move the stance sole: back by its shortfall of the torso's forward motion over it,
        and, just after touchdown, by its share of the landing slip and of settling flat."""
        torso_x_m = _torso_x_in_sole(transform_stance_sole_to_torso)
        # friction gives way as the torso pushes forward over the foot; moving back does not pull it
        forward_m = max(torso_x_m - self._torso_x_over_stance_m, 0.0)
        self._torso_x_over_stance_m = torso_x_m
        self._stance_floor_pose = self._stance_floor_pose @ planar_transform(-self._stance_shortfall * forward_m, 0.0, 0.0)
        if self._touchdown_left_s > 0.0:
            share = min(dt_s / self._touchdown_left_s, 1.0)
            dx, dy, dyaw = share * self._touchdown_slip
            self._touchdown_slip -= (dx, dy, dyaw)
            self._touchdown_left_s = max(self._touchdown_left_s - dt_s, 0.0)
            x, y, yaw = planar_pose(self._stance_floor_pose)
            self._stance_floor_pose = planar_transform(x + dx, y + dy, yaw + dyaw)
            # the foot rolls flat at a steady rate, turning the body with it about the sole
            self._stance_tilt = pin.exp6(self._touchdown_tilt * (self._touchdown_left_s / self._touchdown_s)).homogeneous

    def _torso_x_over_stance(self, joints_rad: np.ndarray) -> float:
        """Forward position of the torso in the stance sole frame [m], at the true joints."""
        return _torso_x_in_sole(self.model.transform_sole_to_torso(self.stance, joints_rad))

    def _draw_shortfall(self) -> float:
        d = self.disturbances
        if d.ideal:
            return 0.0
        return float(np.clip(self._rng.normal(d.step_shortfall, d.step_shortfall_sigma), 0.0, 0.95))

    def _land(self, side: str, transform_swing_sole_to_world: np.ndarray, joints_rad: np.ndarray, time_ns: int) -> None:
        x, y, yaw = planar_pose(transform_swing_sole_to_world)
        d = self.disturbances
        self.stance = side
        self._lifted = False
        self._landed_ns = time_ns
        if d.ideal:
            # the whole shortfall and slip at once: the robot jumps back with the landing foot
            x -= d.step_shortfall * (x - self.stance_pose[0, 3])
            x += self._rng.normal(0.0, d.landing_slip_sigma_m)
            y += self._rng.normal(0.0, d.landing_slip_sigma_m)
            yaw += self._rng.normal(0.0, d.landing_slip_yaw_sigma_rad)
            self._stance_floor_pose = planar_transform(x, y, yaw)
            self.landings.append(Landing(time_ns, side, x, y, yaw))
            return
        # the foot touches down as it is, tilted and just above the floor; it settles and
        # slips during the touchdown, and its shortfall accrues during the stance
        self._stance_floor_pose = planar_transform(x, y, yaw)
        tilt = np.linalg.inv(self._stance_floor_pose) @ transform_swing_sole_to_world
        self._touchdown_tilt = pin.log6(se3_from_matrix(tilt))
        self._stance_tilt = tilt
        self._stance_shortfall = self._draw_shortfall()
        sigma = (d.landing_slip_sigma_m, d.landing_slip_sigma_m, d.landing_slip_yaw_sigma_rad)
        self._touchdown_slip = self._rng.normal(0.0, sigma)
        self._touchdown_left_s = self._touchdown_s
        self._torso_x_over_stance_m = self._torso_x_over_stance(joints_rad)
        self.landings.append(Landing(time_ns, side, x, y, yaw, self._stance_shortfall))


_IDENTITY = np.eye(4)
_IDENTITY.flags.writeable = False


def _is_identity(transform: np.ndarray) -> bool:
    """Whether a 4x4 transform is the identity (to rounding)."""
    return bool(np.abs(transform - _IDENTITY).max() < 1e-12)


def _torso_x_in_sole(transform_sole_to_torso: np.ndarray) -> float:
    """Forward (x) position of the torso origin in a sole frame [m], from that sole's pose
    in the torso frame."""
    rotation, translation = transform_sole_to_torso[:3, :3], transform_sole_to_torso[:3, 3]
    return float(-(rotation.T @ translation)[0])
