"""Foot contact from the foot pressure sensors: a threshold with hysteresis per foot.

NAO reports each foot's FSR total weight [kg]. A foot is loaded once its total rises past
``contact_kg`` and stays loaded until it falls below ``release_kg``: the gap keeps a foot
that brushes the floor, or rocks on it, from flickering between the two states.
"""

from __future__ import annotations

from nao_lab.errors import ConfigError

SIDES = ("left", "right")


class FootContact:
    """Which feet bear weight, from their FSR totals.

    Args:
        contact_kg: A foot's total above this makes it loaded [kg].
        release_kg: A loaded foot's total below this makes it free again [kg].

    Raises:
        ConfigError: ``release_kg`` is not below ``contact_kg``, or either is negative.
    """

    def __init__(self, contact_kg: float = 0.8, release_kg: float = 0.4):
        if not 0.0 <= release_kg < contact_kg:
            raise ConfigError(f"the FSR release threshold ({release_kg} kg) must be below the contact threshold ({contact_kg} kg) and >= 0")
        self.contact_kg = float(contact_kg)
        self.release_kg = float(release_kg)
        self.loaded = {side: False for side in SIDES}

    def update(self, foot_weight_kg: tuple[float, float]) -> dict[str, bool]:
        """Update with the (left, right) totals [kg]; the loaded state of each foot."""
        for side, weight_kg in zip(SIDES, foot_weight_kg):
            if self.loaded[side]:
                self.loaded[side] = not weight_kg < self.release_kg
            else:
                self.loaded[side] = weight_kg > self.contact_kg
        return dict(self.loaded)
