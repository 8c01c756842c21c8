"""The desired outputs h_d(t, θ) = [x_d(t); f(s)] of Eq. (10), and their time derivative."""

from __future__ import annotations

import numpy as np

from nao_lab.gait.gait import Gait
from nao_lab.gait.trajectory import XdProfile
from nao_lab.model.output_names import N_OUTPUTS


def desired_outputs(gait: Gait, xd: XdProfile, stance: str, t_s: float, theta_m: float) -> tuple[np.ndarray, float]:
    """h_d(t, θ) in R^23 and the phase s used (clamped into [0, 1]).

    Args:
        gait: The gait (one step, mirrored for the other foot).
        xd: The desired trajectory x_d(t) along X_W.
        stance: Stance side of the current step.
        t_s: Time since the trial start [s].
        theta_m: Phase variable θ = x_b - x_st [m] (or θ_d = x_d - x_st in open loop).
    """
    s = gait.phase(theta_m)
    h = np.empty(N_OUTPUTS)
    h[0] = xd.position(t_s)
    h[1:] = gait.f(stance, s)
    return h, s


def desired_output_rate(gait: Gait, xd: XdProfile, stance: str, t_s: float, theta_m: float, theta_rate_m_s: float) -> np.ndarray:
    """dh_d/dt = [x_d'(t); f'(s) ds/dt] with ds/dt = θ' / (θ_end - θ_start), unclamped s."""
    s = (theta_m - gait.theta_start_m) / gait.step_length_m
    _, df_ds, _ = gait.f_derivatives(stance, s)
    rate = np.empty(N_OUTPUTS)
    rate[0] = xd.velocity(t_s)
    rate[1:] = df_ds * theta_rate_m_s / gait.step_length_m
    return rate
