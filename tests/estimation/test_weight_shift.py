"""A step's weight shift from the feet's pressure: the swing foot must give up its weight
during the step and bear weight again for its landing to count."""

from __future__ import annotations

import pytest

from nao_lab.estimation.weight_shift import WeightShift


def test_a_step_that_lifts_the_swing_foot_and_puts_it_down_moved_the_weight():
    shift = WeightShift(contact_kg=0.8, release_kg=0.4, min_total_kg=1.5)
    both = shift.update("left", (2.6, 2.7))  # standing on both feet: the right one bears weight
    assert both.swing_loaded is True and both.swing_freed is False and both.weight_moved is False
    lifted = shift.update("left", (5.3, 0.0))
    assert lifted.swing_loaded is False and lifted.swing_freed is True and lifted.weight_moved is False
    down = shift.update("left", (2.0, 3.3))
    assert down.weight_moved is True and down.foot_weight_kg == (2.0, 3.3)


def test_after_a_landing_the_old_stance_foot_must_be_freed_before_its_own_landing_counts():
    shift = WeightShift()
    for weights in ((2.6, 2.7), (5.3, 0.0), (2.0, 3.3)):
        shift.update("left", weights)
    shift.landed()
    # the new swing foot (the left) never leaves the floor: its landing moved nothing
    for weights in ((2.0, 3.3), (1.5, 3.8), (1.2, 4.1), (2.5, 2.8)):
        reading = shift.update("right", weights)
        assert reading.swing_loaded is True and reading.weight_moved is False
    assert shift.update("right", (0.0, 5.3)).weight_moved is False  # lifted at last
    assert shift.update("right", (1.0, 4.3)).weight_moved is True


def test_a_foot_that_rocks_between_the_thresholds_is_not_freed():
    shift = WeightShift(contact_kg=0.8, release_kg=0.4)
    shift.update("left", (2.6, 2.7))
    for right_kg in (0.7, 0.5, 0.45, 0.6, 1.2):  # never below the release threshold
        reading = shift.update("left", (5.3 - right_kg, right_kg))
    assert reading.swing_freed is False and reading.weight_moved is False


@pytest.mark.parametrize("weights", [None, (0.0, 0.0), (0.5, 0.4)])
def test_no_reading_of_a_robot_on_its_feet_leaves_the_landing_to_the_kinematics(weights):
    shift = WeightShift(min_total_kg=1.5)
    reading = shift.update("left", weights)
    assert reading.swing_loaded is None and reading.weight_moved is None and reading.foot_weight_kg is None
