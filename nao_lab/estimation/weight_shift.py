"""Whether a step moved the weight, from the feet's pressure sensors.

The kinematic landing test puts the swing sole at the floor from the stance sole (taken
flat) and the joint angles. A robot whose hip and ankle roll servos saturate in the weight
shift (a NAO held to its rated torques) leans where the kinematics do not see it: they put a
foot still in the air on the floor, or see a foot that never gave up its weight lift and come
down, and the test reports a landing that moved nothing. The controller's stance then ends
opposite the true one. A step that really happened left its swing foot bearing no weight for
a while (its FSR total below the release threshold of ``FootContact``'s hysteresis) and ends
with that foot bearing weight (above the contact threshold). Until both are seen, the
kinematics' landing is no landing. On the physics NAO a normal landing's FSR confirm it one
control period after the kinematics (the kinematics' contact height is 2 mm).

The readings must add up to a robot on its feet (``min_total_kg``): a peer that does not
simulate the sensors gives none, and the landing is then judged by the kinematics alone, as
without sensors.
"""

from __future__ import annotations

from dataclasses import dataclass

from nao_lab.estimation.foot_contact import FootContact
from nao_lab.model.joints import OTHER_SIDE


@dataclass(frozen=True)
class StepPressure:
    """What the pressure sensors say of the current step at one reading.

    Attributes:
        swing_loaded: Whether the swing foot bears weight (hysteresis); None: no usable reading.
        weight_moved: Whether the step moved the weight: the swing foot bore no weight at
            some reading since the step began (the stance foot carried the robot) and bears
            weight now; None: no usable reading.
        foot_weight_kg: The (left, right) totals [kg]; None: no usable reading.
        swing_freed: Whether the swing foot bore no weight at some reading of the step.
    """

    swing_loaded: bool | None
    weight_moved: bool | None
    foot_weight_kg: tuple[float, float] | None
    swing_freed: bool | None = None


class WeightShift:
    """The swing foot's load and the step's weight shift, from the FSR totals.

    Args:
        contact_kg, release_kg: The contact thresholds with hysteresis (see FootContact) [kg].
        min_total_kg: Totals of both feet below this are no reading of a robot on its feet [kg].
    """

    def __init__(self, contact_kg: float = 0.8, release_kg: float = 0.4, min_total_kg: float = 1.5):
        self.contact = FootContact(contact_kg, release_kg)
        self.min_total_kg = float(min_total_kg)
        self._freed = False  # the swing foot bore no weight at a reading of this step

    def update(self, stance: str, foot_weight_kg: tuple[float, float] | None) -> StepPressure:
        """Fold in one reading of the (left, right) totals [kg], the step's stance being ``stance``."""
        if foot_weight_kg is None or sum(foot_weight_kg) < self.min_total_kg:
            return StepPressure(None, None, None, None)
        weights = (float(foot_weight_kg[0]), float(foot_weight_kg[1]))
        loaded = self.contact.update(weights)
        swing_loaded = loaded[OTHER_SIDE[stance]]
        self._freed = self._freed or not swing_loaded
        return StepPressure(swing_loaded, self._freed and swing_loaded, weights, self._freed)

    def landed(self) -> None:
        """A landing ended the step: the next one's swing foot (the old stance) bears the
        weight until the robot shifts it."""
        self._freed = False
