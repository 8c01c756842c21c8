"""Scores of a walk, the same names for simulations and trials.

All errors are of the true (or, on hardware, the best available) base position against the
desired one. "Second half" metrics skip the convergence from the initial error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Foothold:
    """Where a foot landed.

    Attributes:
        t_s: Landing time since the trial start [s].
        side: "left" or "right".
        x_m, y_m, yaw_rad: Its pose on the floor in the world.
        nominal_y_m: Its nominal lateral position [m].
    """

    t_s: float
    side: str
    x_m: float
    y_m: float
    yaw_rad: float
    nominal_y_m: float


def walk_metrics(
    times_s: np.ndarray,
    x_base_m: np.ndarray,
    x_desired_m: np.ndarray,
    y_base_m: np.ndarray,
    y_desired_m: np.ndarray,
    footholds: list[Foothold],
    fell: bool = False,
    aborted: bool = False,
) -> dict:
    """The metric dictionary of `nao-lab simulate` and `nao-lab run-trial`.

    Keys: duration_s, steps, rms_x_error_m and max_abs_x_error_m (second half),
    final_x_error_m, rms_y_error_m (second half), max_abs_foot_y_error_m, fell, aborted.
    """
    times_s = np.asarray(times_s, dtype=float)
    ex = np.asarray(x_base_m) - np.asarray(x_desired_m)
    ey = np.asarray(y_base_m) - np.asarray(y_desired_m)
    duration = float(times_s[-1] - times_s[0]) if len(times_s) else 0.0
    half = times_s >= times_s[0] + 0.5 * duration if len(times_s) else np.zeros(0, bool)
    foot_errors = [abs(f.y_m - f.nominal_y_m) for f in footholds]
    return {
        "duration_s": duration,
        "steps": len(footholds),
        "rms_x_error_m": float(np.sqrt(np.mean(ex[half] ** 2))) if half.any() else float("nan"),
        "max_abs_x_error_m": float(np.max(np.abs(ex[half]))) if half.any() else float("nan"),
        "final_x_error_m": float(ex[-1]) if len(ex) else float("nan"),
        "rms_y_error_m": float(np.sqrt(np.mean(ey[half] ** 2))) if half.any() else float("nan"),
        "max_abs_foot_y_error_m": float(max(foot_errors)) if foot_errors else 0.0,
        "fell": bool(fell),
        "aborted": bool(aborted),
    }
