"""Leg motor torques of a sampled step against NAO's ratings: the torque check of `check-gait`.

The torques come from the inverse dynamics pass that gives the ZMP
(:func:`nao_lab.control.feasibility.check_gait`): pinocchio's RNEA on the free-flyer model
returns, in its first six entries, the wrench the base would need from outside, and in the
others joint torques as if that wrench acted on the torso. On NAO it acts on the stance
sole, so the sole's wrench is solved from the base rows of its contact Jacobian and moved to
the joints (no second dynamics pass). One motor drives both HipYawPitch joints, so its torque
is the sum of the two joints' (the hip-coupling constraint of :mod:`nao_lab.model.constraints`
carries the rest).

The gait model has no double support: the swing foot lands in an instantaneous impact
(Eq. 9), so single support is the whole step.

Peaks are held against each joint's rated effort (``effort_limit_nm`` of the joint table),
RMS values against a continuous rating, the rated effort times
:data:`CONTINUOUS_TORQUE_FRACTION`. A continuous rating is a thermal one, and a motor's
thermal time constant (tens of seconds) spans many steps: the RMS it bounds is that of the
periodic walk, a stride, in which each leg joint stands one step and swings the next. The
steps mirror, so a joint's swing step is its mirror joint's in the sampled step, and its
stride RMS is sqrt((RMS_joint^2 + RMS_mirror^2) / 2). The RMS over the sampled step alone is
reported too: for the stance joints it is the load of a whole single support.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nao_lab.model.joints import HIP_COUPLING, LEG_JOINTS, joint_index, mirror_joint_name
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.pin import pin

#: Continuous torque rating of a leg joint as a fraction of its rated effort [-]. NAO
#: publishes no continuous rating at the joint. The V6 datasheet's continuous motor torque
#: times the gear ratio (the motor table of params.py) is 2.33 N m at HipPitch, KneePitch and
#: AnklePitch, 0.77 of their rated 3.023 N m, and 3.58 N m at the roll and yaw-pitch joints,
#: 1.07 of their 3.348 N m. We take the tighter ratio for every leg joint, rounded down to
#: 0.75 for the gearbox's (unpublished) losses: a joint may reach its rated effort briefly but
#: hold at most three quarters of it over a stride.
CONTINUOUS_TORQUE_FRACTION = 0.75

#: The leg motors, in JOINT_NAMES order: LHipYawPitch stands for the one motor of both.
LEG_MOTOR_NAMES: tuple[str, ...] = tuple(n for n in LEG_JOINTS["left"] + LEG_JOINTS["right"] if n != HIP_COUPLING[1])


def stance_motor_torques(model: NaoModel, q: np.ndarray, rnea_tau: np.ndarray, stance: str) -> np.ndarray:
    """Leg motor torques (LEG_MOTOR_NAMES order) [N m] with the floor's wrench on the stance sole.

    Args:
        model: The robot model.
        q: The configuration.
        rnea_tau: ``pin.rnea(q, v, a)`` at that configuration (nv entries; copied by the caller,
            since pinocchio reuses its buffer).
        stance: "left" or "right": the foot on the floor.
    """
    jacobian = pin.computeFrameJacobian(model.model, model.data, q, model.frame_id(SOLE_FRAMES[stance]), pin.LOCAL)
    # the base rows: rnea_tau[:6] = J_base^T f, with J_base (the base-to-sole adjoint) invertible
    sole_wrench = np.linalg.solve(jacobian[:, :6].T, rnea_tau[:6])
    joint_tau = (rnea_tau - jacobian.T @ sole_wrench)[model.v_index]
    left, right = model.hip_coupling_index
    joint_tau[left] += joint_tau[right]
    return joint_tau[[joint_index(n) for n in LEG_MOTOR_NAMES]]


@dataclass(frozen=True)
class JointTorque:
    """One leg motor over a step.

    Attributes:
        joint: Its joint name (LHipYawPitch for the shared hip motor).
        peak_nm: Largest |torque| over the step [N m].
        rms_nm: Root mean square torque over the step [N m].
        stride_rms_nm: Root mean square torque over a stride (this step and the mirrored
            next one) [N m]: what the continuous rating bounds.
        rated_nm: Rated effort [N m].
        continuous_nm: Continuous rating [N m].
    """

    joint: str
    peak_nm: float
    rms_nm: float
    stride_rms_nm: float
    rated_nm: float
    continuous_nm: float

    @property
    def peak_ratio(self) -> float:
        """Peak / rated effort."""
        return self.peak_nm / self.rated_nm

    @property
    def rms_ratio(self) -> float:
        """Stride RMS / continuous rating."""
        return self.stride_rms_nm / self.continuous_nm

    def to_dict(self) -> dict:
        """A JSON-ready mapping, with both ratios."""
        return {
            "joint": self.joint,
            "peak_nm": self.peak_nm,
            "rms_nm": self.rms_nm,
            "stride_rms_nm": self.stride_rms_nm,
            "rated_nm": self.rated_nm,
            "continuous_nm": self.continuous_nm,
            "peak_ratio": self.peak_ratio,
            "rms_ratio": self.rms_ratio,
        }


def rated_efforts_nm(model: NaoModel) -> np.ndarray:
    """Rated effort of each leg motor (LEG_MOTOR_NAMES order) [N m], from the joint table."""
    return model.effort_limit_nm[[joint_index(n) for n in LEG_MOTOR_NAMES]]


def _mirror_motor(name: str) -> str:
    # the shared hip motor is its own mirror image
    return name if name == HIP_COUPLING[0] else mirror_joint_name(name)


#: For each leg motor, the column of its mirror image (LEG_MOTOR_NAMES order).
_MIRROR_COLUMNS = np.array([LEG_MOTOR_NAMES.index(_mirror_motor(n)) for n in LEG_MOTOR_NAMES])


def peak_and_rms_nm(torques_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per leg motor: peak |torque|, RMS over the step and RMS over the stride [N m].

    Args:
        torques_nm: Samples x LEG_MOTOR_NAMES, evenly spaced in time over one step.
    """
    torques_nm = np.asarray(torques_nm, dtype=float)
    mean_square = np.mean(torques_nm**2, axis=0)
    return np.abs(torques_nm).max(axis=0), np.sqrt(mean_square), np.sqrt(0.5 * (mean_square + mean_square[_MIRROR_COLUMNS]))


def step_torques(model: NaoModel, torques_nm: np.ndarray) -> list[JointTorque]:
    """Each leg motor's torques over the samples ``torques_nm`` (samples x LEG_MOTOR_NAMES)."""
    peaks, rms, stride_rms = peak_and_rms_nm(torques_nm)
    rated = rated_efforts_nm(model)
    return [
        JointTorque(name, float(p), float(r), float(sr), float(limit), float(CONTINUOUS_TORQUE_FRACTION * limit))
        for name, p, r, sr, limit in zip(LEG_MOTOR_NAMES, peaks, rms, stride_rms, rated)
    ]
