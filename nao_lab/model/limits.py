"""The hardware boundary: joint targets are clamped and NaN-checked before any robot gets them.

Raising in the middle of a step is worse than a clamped command (STYLE: validation policy),
so this clamps and warns, rate-limited, and reports what it did. It lives with the model
(the limits are the parameter table's) so that both the controller and the robots that
enforce their own limits use the one guard.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

LOGGER = logging.getLogger(__name__)


@dataclass(frozen=True)
class SanitizedTargets:
    """Targets after the boundary checks.

    Attributes:
        positions_rad: Safe targets, within limits and finite.
        clamped: Names of joints whose target was clamped to a limit.
        non_finite: Names of joints whose target was NaN/inf and was replaced.
    """

    positions_rad: np.ndarray
    clamped: tuple[str, ...]
    non_finite: tuple[str, ...]


class TargetGuard:
    """Clamp joint targets to limits and speeds; replace non-finite ones by the last safe value.

    Args:
        names: Joint names, in the order of the target vectors.
        lower_rad: Lower limits [rad].
        upper_rad: Upper limits [rad].
        velocity_limit_rad_s: Speed limits [rad/s]; None for no rate limit.
        warn_interval_s: At most one warning per this many seconds.
    """

    def __init__(
        self,
        names: tuple[str, ...],
        lower_rad: np.ndarray,
        upper_rad: np.ndarray,
        velocity_limit_rad_s: np.ndarray | None = None,
        warn_interval_s: float = 1.0,
    ):
        self.names = tuple(names)
        self.lower_rad = np.asarray(lower_rad, dtype=float)
        self.upper_rad = np.asarray(upper_rad, dtype=float)
        self.velocity_limit_rad_s = None if velocity_limit_rad_s is None else np.asarray(velocity_limit_rad_s, dtype=float)
        self.warn_interval_s = warn_interval_s
        self._last_safe: np.ndarray | None = None
        self._last_warning = -np.inf

    def reset(self, positions_rad: np.ndarray) -> None:
        """Set the reference the rate limit and NaN replacement start from."""
        self._last_safe = np.clip(np.asarray(positions_rad, dtype=float), self.lower_rad, self.upper_rad)

    def __call__(self, positions_rad: np.ndarray, dt_s: float | None = None) -> SanitizedTargets:
        """Safe targets for ``positions_rad``; ``dt_s`` since the last call enables the rate limit."""
        targets = np.array(positions_rad, dtype=float)
        bad = ~np.isfinite(targets)
        if bad.any():
            fallback = self._last_safe if self._last_safe is not None else 0.5 * (self.lower_rad + self.upper_rad)
            targets[bad] = fallback[bad]
        clamped = (targets < self.lower_rad) | (targets > self.upper_rad)
        targets = np.clip(targets, self.lower_rad, self.upper_rad)
        if dt_s is not None and self.velocity_limit_rad_s is not None and self._last_safe is not None:
            step = self.velocity_limit_rad_s * dt_s
            targets = np.clip(targets, self._last_safe - step, self._last_safe + step)
        self._last_safe = targets
        result = SanitizedTargets(
            targets,
            tuple(n for n, c in zip(self.names, clamped) if c),
            tuple(n for n, b in zip(self.names, bad) if b),
        )
        if result.clamped or result.non_finite:
            now = time.monotonic()
            if now - self._last_warning >= self.warn_interval_s:
                self._last_warning = now
                LOGGER.warning("joint targets sanitised: clamped %s, non-finite %s", result.clamped, result.non_finite)
        return result
