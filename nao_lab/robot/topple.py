"""A robot toppling about an edge of its stance sole: the kinematic mock's fall.

The body turns rigidly about one edge of the sole (the toe or heel for a fall forward or
backward, the outer or inner edge for one sideways) at a fixed rate, until it lies on the
floor at 90 deg. The turn is expressed in the stance sole frame, so the mock composes it onto
the sole's pose on the floor; the joints meanwhile keep following their targets.
"""

from __future__ import annotations

import math

import numpy as np

from nao_lab.errors import NaoLabError
from nao_lab.math.rotations import rigid_inverse
from nao_lab.model.pin import pin

#: The fall's axes: "pitch" forward or backward, "roll" sideways.
TOPPLE_AXES = ("pitch", "roll")
#: A toppled robot lies on the floor [rad].
LYING_ANGLE_RAD = 0.5 * math.pi


class Topple:
    """The toppling state: none, under way, or lying on the floor."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """No toppling (the robot stands on its sole, or was set back on its feet)."""
        self.rate_rad_s = 0.0
        self.angle_rad = 0.0
        #: The edge's frame in the stance sole frame; the body turns about its y axis.
        self.transform_edge_to_sole = np.eye(4)

    @property
    def active(self) -> bool:
        """Whether the robot is toppling or lies toppled."""
        return self.rate_rad_s != 0.0 or self.angle_rad != 0.0

    @property
    def lying(self) -> bool:
        """Whether it has come to lie on the floor."""
        return abs(self.angle_rad) >= LYING_ANGLE_RAD

    def start(self, rate_rad_s: float, axis: str, sole_outline_m: np.ndarray, stance: str) -> None:
        """Topple from now on, about an edge of the stance sole, from upright.

        Args:
            rate_rad_s: The turn's rate [rad/s]: forward (pitch) or outward (roll) when
                positive, backward or inward when negative.
            axis: "pitch" (about the toe, or the heel) or "roll" (about the outer, or inner, edge).
            sole_outline_m: (N, 2) outline of the stance sole in its own frame [m].
            stance: The stance side ("left" or "right"), whose outer edge is +y on the left.

        Raises:
            NaoLabError: ``axis`` is neither "pitch" nor "roll".
        """
        if axis not in TOPPLE_AXES:
            raise NaoLabError(f"tip_over axis must be 'pitch' or 'roll', got {axis!r}")
        self.angle_rad = 0.0
        edge_frame = np.eye(4)
        if axis == "pitch":
            # forward is a positive turn about the sole's y axis, through the toe (the heel
            # backward)
            edge_frame[0, 3] = sole_outline_m[:, 0].max() if rate_rad_s >= 0.0 else sole_outline_m[:, 0].min()
            self.rate_rad_s = float(rate_rad_s)
        else:
            # the left foot's outer edge is its +y side, and a fall to the left a negative
            # turn about its x axis; the right foot mirrors both
            outward = 1.0 if stance == "left" else -1.0
            edge = outward if rate_rad_s >= 0.0 else -outward
            edge_frame[1, 3] = sole_outline_m[:, 1].max() if edge > 0 else sole_outline_m[:, 1].min()
            # the edge frame's y axis is the sole's x axis (z stays up)
            edge_frame[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
            # a turn about the edge frame's y axis is one about the sole's -x: it lowers the +y side
            self.rate_rad_s = abs(float(rate_rad_s)) * edge
        self.transform_edge_to_sole = edge_frame

    def advance(self, dt_s: float) -> None:
        """Turn on for ``dt_s`` [s], stopping where the body lies on the floor."""
        self.angle_rad = float(np.clip(self.angle_rad + self.rate_rad_s * dt_s, -LYING_ANGLE_RAD, LYING_ANGLE_RAD))

    def transform(self) -> np.ndarray:
        """The toppling so far, in the stance sole frame: a turn about the edge's y axis."""
        if self.angle_rad == 0.0:
            return np.eye(4)
        turn = np.eye(4)
        turn[:3, :3] = pin.utils.rotate("y", self.angle_rad)
        return self.transform_edge_to_sole @ turn @ rigid_inverse(self.transform_edge_to_sole)
