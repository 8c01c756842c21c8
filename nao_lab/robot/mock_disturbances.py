"""How the kinematic mock departs from the nominal NAO: its seeded disturbances.

A simulated plant must not be the controller's own model. These settings say how far the mock
(:mod:`nao_lab.robot.kinematic_mock`) is from the datasheet NAO the controller believes in, and
seed every draw; ``MockDisturbances.none()`` is the idealised robot. The trial's config section
``mock`` builds one (:mod:`nao_lab.config`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nao_lab.errors import NaoLabError


@dataclass(frozen=True)
class MockDisturbances:
    """How the mock departs from the nominal NAO, and its seeded disturbances.

    Attributes:
        ideal: The idealised robot: nominal model, ``servo_time_constant_s`` on every joint,
            no encoder offset, the shortfall as one deterministic jump at each landing.
        link_scale_range: Largest relative error of each link length [-] (not ideal).
        encoder_offset_sigma_rad: Sigma of each joint's fixed encoder offset [rad] (not ideal).
        servo_time_constant_s: The ideal robot's servo time constant, every joint [s].
        servo_time_constant_range_s: (min, max) of the uniform draw of each joint's servo
            time constant [s] (not ideal).
        step_shortfall: Mean fraction of each step's forward length lost (compliance and
            slip) [-]. Not ideal: the stance foot slides back by this fraction of the torso's
            forward motion over it; ideal: the landing foot lands short by it.
        step_shortfall_sigma: Sigma of the per-step draw of the shortfall [-] (not ideal).
        landing_slip_sigma_m: Random slip of the landing foot, per axis x and y [m].
        landing_slip_yaw_sigma_rad: Random yaw slip of the landing foot [rad].
        touchdown_s: A landing foot settles flat and slips over this long after touchdown
            [s] (not ideal; the ideal robot's foot is flattened and slipped at once).
        encoder_noise_sigma_rad: White noise on every joint reading [rad].
        seed: Seed of the random generator: every draw above comes from it.
    """

    ideal: bool = False
    link_scale_range: float = 0.02
    encoder_offset_sigma_rad: float = math.radians(0.1)
    servo_time_constant_s: float = 0.03
    servo_time_constant_range_s: tuple[float, float] = (0.02, 0.05)
    step_shortfall: float = 0.15
    step_shortfall_sigma: float = 0.05
    landing_slip_sigma_m: float = 0.002
    landing_slip_yaw_sigma_rad: float = math.radians(0.5)
    touchdown_s: float = 0.1
    encoder_noise_sigma_rad: float = math.radians(0.1)
    seed: int = 0

    def __post_init__(self) -> None:
        low, high = self.servo_time_constant_range_s
        if self.servo_time_constant_s <= 0 or not 0 < low <= high:
            raise NaoLabError(f"servo time constants must be > 0 and ordered, got {self.servo_time_constant_s} and ({low}, {high})")
        if not 0.0 <= self.step_shortfall < 1.0:
            raise NaoLabError(f"step_shortfall must be in [0, 1), got {self.step_shortfall}")

    @classmethod
    def none(cls, servo_time_constant_s: float = 0.03) -> MockDisturbances:
        """No disturbance at all: the ideal robot, exact and without slip."""
        return cls(
            ideal=True,
            link_scale_range=0.0,
            encoder_offset_sigma_rad=0.0,
            servo_time_constant_s=servo_time_constant_s,
            step_shortfall=0.0,
            step_shortfall_sigma=0.0,
            landing_slip_sigma_m=0.0,
            landing_slip_yaw_sigma_rad=0.0,
            encoder_noise_sigma_rad=0.0,
        )
