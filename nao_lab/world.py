"""Ground truth of a simulated world, for the synthetic camera and for scoring.

The controller never reads it: it is what a motion-capture system would tell, and only
simulated backends can publish it. It sits below both the robot backends (which publish
it) and the vision stack (whose synthetic camera renders it), so neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class WorldState:
    """True poses of the robot's bodies at one instant.

    Attributes:
        stamp_ns: Time of the state [ns], on the run's clock.
        transform_torso_to_world: 4x4 homogeneous pose of the torso (floating base) frame.
        transform_left_sole_to_world: 4x4 pose of the left sole frame (x forward, y left,
            z up, origin on the sole plane under the ankle).
        transform_right_sole_to_world: 4x4 pose of the right sole frame.
        stance: "left" or "right": the foot pinned to the floor.
    """

    stamp_ns: int
    transform_torso_to_world: np.ndarray
    transform_left_sole_to_world: np.ndarray
    transform_right_sole_to_world: np.ndarray
    stance: str

    def transform_sole_to_world(self, side: str) -> np.ndarray:
        """Pose of the sole of ``side`` ("left" or "right")."""
        return self.transform_left_sole_to_world if side == "left" else self.transform_right_sole_to_world


class WorldStateProvider(Protocol):
    """Anything that can tell the true world state (simulated robots)."""

    def world_state(self) -> WorldState:
        """The current true world state."""
        ...
