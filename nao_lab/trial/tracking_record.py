"""What a trial records, tick by tick, for its tracking metrics: the base against x_d(t).

Per tick: the base's (x, y) in the world and the desired one, and, with a ground truth, how
far the estimate was from the true base. Per step: the foothold, true where a simulator tells
it, else where the controller believed it landed. :func:`nao_lab.trial.metrics.trial_metrics`
turns the record into the trial's figures.
"""

from __future__ import annotations

import numpy as np

from nao_lab.control.position_controller import ControlOutput
from nao_lab.estimation.base_estimator import BaseEstimate
from nao_lab.math.rotations import planar_pose
from nao_lab.trial.metrics import Foothold
from nao_lab.world import WorldState


class TrackingRecord:
    """The per-tick series and the footholds, grown in place.

    Args:
        nominal_foot_y_m: The gait's nominal lateral foothold per side [m].
    """

    def __init__(self, nominal_foot_y_m: dict[str, float]):
        self.nominal_foot_y_m = nominal_foot_y_m
        self.t_s: list[float] = []
        #: The true base where a ground truth tells it, else the estimate [m].
        self.x_base_m: list[float] = []
        self.y_base_m: list[float] = []
        self.x_desired_m: list[float] = []
        self.y_desired_m: list[float] = []
        #: The estimate's distance from the true base, with a ground truth [m].
        self.estimate_error_m: list[float] = []
        self.footholds: list[Foothold] = []
        self._truth_stance: str | None = None

    def add(self, t_s: float, estimate: BaseEstimate, output: ControlOutput, truth: WorldState | None) -> None:
        """One tick: the estimate the controller used, its output, and the truth (None: none)."""
        self.t_s.append(t_s)
        self.x_desired_m.append(float(output.h_desired[0]))
        self.y_desired_m.append(float(output.h_desired[1]))
        estimated = estimate.position_base_in_world
        if truth is not None:
            true_xy = truth.transform_torso_to_world[:2, 3]
            self.x_base_m.append(float(true_xy[0]))
            self.y_base_m.append(float(true_xy[1]))
            self.estimate_error_m.append(float(np.hypot(*(estimated[:2] - true_xy))))
            if truth.stance != self._truth_stance:
                if self._truth_stance is not None:  # (the first stance is the start's, no step)
                    self._foothold(t_s, truth.stance, truth.transform_sole_to_world(truth.stance))
                self._truth_stance = truth.stance
        else:
            self.x_base_m.append(float(estimated[0]))
            self.y_base_m.append(float(estimated[1]))
            if output.switched:
                self._foothold(t_s, output.stance, output.transform_stance_sole_to_world)

    def _foothold(self, t_s: float, side: str, transform_sole_to_world: np.ndarray) -> None:
        x, y, yaw = planar_pose(transform_sole_to_world)
        self.footholds.append(Foothold(t_s, side, x, y, yaw, self.nominal_foot_y_m[side]))
