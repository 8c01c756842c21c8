"""Ground truth of a simulated world, for the synthetic camera and for scoring.

The controller never reads it: it is what a motion-capture system would tell, and only
simulated backends can publish it. It sits below both the robot backends (which publish
it) and the vision stack (whose synthetic camera renders it), so neither imports the other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class SoleContacts:
    """The floor's push on the soles at one instant (simulation ground truth).

    Attributes:
        stamp_ns: Time of the state [ns].
        force_left_n: Total contact force on the left sole, world axes [N].
        force_right_n: Total contact force on the right sole, world axes [N].
        zmp_in_world: The centre of pressure of all sole contacts on the floor (the ZMP on
            flat ground), (x, y) [m]; None when no sole touches the floor.
    """

    stamp_ns: int
    force_left_n: np.ndarray
    force_right_n: np.ndarray
    zmp_in_world: np.ndarray | None

    def normal_force_n(self, side: str) -> float:
        """The vertical push of the floor on the ``side`` sole [N]."""
        return float((self.force_left_n if side == "left" else self.force_right_n)[2])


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
        contacts: The floor's push on the soles, where the simulation computes it (physics).
        physics: The MuJoCo world's (qpos, qvel) of this instant, where the world is MuJoCo's:
            what a rendered camera draws the whole robot from.
    """

    stamp_ns: int
    transform_torso_to_world: np.ndarray
    transform_left_sole_to_world: np.ndarray
    transform_right_sole_to_world: np.ndarray
    stance: str
    contacts: SoleContacts | None = None
    physics: tuple[np.ndarray, np.ndarray] | None = None

    def transform_sole_to_world(self, side: str) -> np.ndarray:
        """Pose of the sole of ``side`` ("left" or "right")."""
        return self.transform_left_sole_to_world if side == "left" else self.transform_right_sole_to_world


class WorldStateProvider(Protocol):
    """Anything that can tell the true world state (simulated robots)."""

    def world_state(self) -> WorldState:
        """The current true world state."""
        ...


class GroundTruth:
    """The optional ground-truth provider of a trial, beside (not part of) the robot.

    A simulated robot publishes its world at once; a NAOqi emulator only once the robot is
    connected (its world is a service of the session); a real NAO never. The trial asks
    :meth:`provider` when it starts and scores against the truth only if there is one.

    Args:
        lookup: Returns the provider, or None when the robot publishes no world; called once,
            on first use.
    """

    def __init__(self, lookup: Callable[[], WorldStateProvider | None]):
        self._lookup = lookup
        self._provider: WorldStateProvider | None = None
        self._looked_up = False

    def provider(self) -> WorldStateProvider | None:
        """The world state provider, or None when there is no ground truth."""
        if not self._looked_up:
            self._provider = self._lookup()
            self._looked_up = True
        return self._provider

    def world_state(self) -> WorldState:
        """The true world state now.

        Raises:
            NaoLabError: There is no ground truth (a real robot).
        """
        provider = self.provider()
        if provider is None:
            from nao_lab.errors import NaoLabError

            raise NaoLabError("this robot publishes no world state: only a simulated robot or the NAOqi emulator has a ground truth")
        return provider.world_state()

    @classmethod
    def none(cls) -> GroundTruth:
        """No ground truth at all."""
        return cls(lambda: None)
