"""Desired global-position trajectories x_d(t) along the path G_d (the X_W axis).

The paper's stability argument (Section III.D) needs x_d continuously differentiable in t,
so every profile here is C1 by construction and :func:`check_c1` refuses one that is not.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from nao_lab.errors import ConfigError


class XdProfile(abc.ABC):
    """x_d(t) [m] for t [s] since the trial start."""

    @abc.abstractmethod
    def position(self, t_s: float) -> float:
        """x_d(t) [m]."""

    @abc.abstractmethod
    def velocity(self, t_s: float) -> float:
        """dx_d/dt [m/s]."""

    def acceleration(self, t_s: float, dt_s: float = 1e-4) -> float:
        """d2x_d/dt2 [m/s^2], by central difference of the velocity."""
        return (self.velocity(t_s + dt_s) - self.velocity(t_s - dt_s)) / (2.0 * dt_s)


@dataclass(frozen=True)
class LinearXd(XdProfile):
    """x_d(t) = x0 + v t: the paper's 0.04 t - 0.01 m by default."""

    speed_m_s: float = 0.04
    offset_m: float = -0.01

    def position(self, t_s: float) -> float:
        return self.offset_m + self.speed_m_s * t_s

    def velocity(self, t_s: float) -> float:
        return self.speed_m_s


@dataclass(frozen=True)
class PiecewiseLinearXd(XdProfile):
    """Straight segments through waypoints (t_i, x_i), with parabolic blends at the corners.

    Each corner is replaced by a constant-acceleration blend of ``blend_s`` seconds centred
    on the waypoint, which makes x_d C1. Before the first and after the last waypoint x_d
    continues the first and last segments.
    """

    times_s: tuple[float, ...]
    positions_m: tuple[float, ...]
    blend_s: float = 0.5

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.positions_m) or len(self.times_s) < 2:
            raise ConfigError("needs at least two waypoints with as many times as positions", field="trajectory.waypoints")
        if np.any(np.diff(self.times_s) <= 0):
            raise ConfigError("waypoint times must increase strictly", field="trajectory.waypoints")
        if self.blend_s <= 0.0:
            raise ConfigError(
                "blend_s must be > 0: without blends the corners make x_d not C1 (the paper requires C1)",
                field="trajectory.blend_s",
            )
        if np.any(np.diff(self.times_s) < self.blend_s):
            raise ConfigError("blends would overlap: waypoints must be at least blend_s apart", field="trajectory.blend_s")

    def _slopes(self) -> np.ndarray:
        return np.diff(self.positions_m) / np.diff(self.times_s)

    def _unblended(self, t_s: float) -> tuple[float, float]:
        times, positions, slopes = np.asarray(self.times_s), np.asarray(self.positions_m), self._slopes()
        i = int(np.clip(np.searchsorted(times, t_s) - 1, 0, len(slopes) - 1))
        return positions[i] + slopes[i] * (t_s - times[i]), slopes[i]

    def _corner(self, t_s: float) -> int | None:
        half = 0.5 * self.blend_s
        for i in range(1, len(self.times_s) - 1):
            if abs(t_s - self.times_s[i]) < half:
                return i
        return None

    def position(self, t_s: float) -> float:
        i = self._corner(t_s)
        if i is None:
            return float(self._unblended(t_s)[0])
        slopes, half = self._slopes(), 0.5 * self.blend_s
        t0 = self.times_s[i] - half
        x0 = self.positions_m[i] - slopes[i - 1] * half
        accel = (slopes[i] - slopes[i - 1]) / self.blend_s
        tau = t_s - t0
        return float(x0 + slopes[i - 1] * tau + 0.5 * accel * tau**2)

    def velocity(self, t_s: float) -> float:
        i = self._corner(t_s)
        if i is None:
            return float(self._unblended(t_s)[1])
        slopes, half = self._slopes(), 0.5 * self.blend_s
        accel = (slopes[i] - slopes[i - 1]) / self.blend_s
        return float(slopes[i - 1] + accel * (t_s - self.times_s[i] + half))


@dataclass(frozen=True)
class VaryingSpeedXd(XdProfile):
    """x_d(t) = x0 + v t + A sin(2 pi t / T): a speed that swings by +-2 pi A / T around v."""

    speed_m_s: float = 0.04
    offset_m: float = -0.01
    amplitude_m: float = 0.02
    period_s: float = 10.0

    def __post_init__(self) -> None:
        if self.period_s <= 0.0:
            raise ConfigError("period_s must be > 0", field="trajectory.period_s")

    def position(self, t_s: float) -> float:
        return self.offset_m + self.speed_m_s * t_s + self.amplitude_m * np.sin(2 * np.pi * t_s / self.period_s)

    def velocity(self, t_s: float) -> float:
        w = 2 * np.pi / self.period_s
        return self.speed_m_s + self.amplitude_m * w * np.cos(w * t_s)


def check_c1(profile: XdProfile, duration_s: float, dt_s: float = 1e-3, tolerance: float = 1e-3) -> None:
    """Refuse a profile whose position or velocity jumps anywhere on [0, duration_s].

    Checks that the velocity agrees with the position's finite difference and that
    successive velocities differ by little, on a fine grid.

    Raises:
        ConfigError: x_d is not C1.
    """
    times = np.arange(0.0, duration_s + dt_s, dt_s)
    positions = np.array([profile.position(t) for t in times])
    velocities = np.array([profile.velocity(t) for t in times])
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
        raise ConfigError("x_d(t) is not finite everywhere", field="trajectory")
    slope = np.diff(positions) / dt_s
    mid_velocity = 0.5 * (velocities[1:] + velocities[:-1])
    worst = np.abs(slope - mid_velocity)
    if worst.max() > tolerance:
        t = times[int(worst.argmax())]
        raise ConfigError(f"x_d(t) is not C1: its position jumps near t = {t:.3f} s", field="trajectory")
    jumps = np.abs(np.diff(velocities))
    if jumps.max() > max(tolerance, 50.0 * dt_s * np.abs(velocities).max() + tolerance):
        t = times[int(jumps.argmax())]
        raise ConfigError(f"x_d(t) is not C1: its velocity jumps near t = {t:.3f} s", field="trajectory")
