"""Integration of the hybrid full-order model: fixed-step RK4 with located landings.

Each step is one classical Runge-Kutta step of (q, q') under the torque law, with q advanced
on the configuration manifold (pinocchio's ``integrate``, so the torso quaternion stays a
unit one) by the stages' weighted velocity. The torque law is evaluated at every stage: the
controller is a continuous-time one, as the paper's Eq. (15).

A step that ends past the switching surface (:func:`nao_lab.sim.full_order.landing_event`)
is redone with a shorter step found by the Illinois method (a safeguarded secant) until
the landing instant is known to ``event_tolerance_s``; the impact (Eq. 9) is applied there
and the other foot becomes the stance foot, anchored where it landed.

Constraint drift: RK4 does not keep J q' = 0 and the sole's pose exactly; the Baumgarte
term of :meth:`FullOrderModel.dynamics` (rate ``baumgarte_rate_hz``) pulls the state back
to the constraints, and the reset map restores J q'+ = 0 at every landing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pinocchio as pin

from nao_lab.gait.gait import Gait
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.nao_model import SOLE_FRAMES
from nao_lab.sim.full_order import FullOrderModel, LandingEvent, landing_event
from nao_lab.sim.hybrid import reset_map

#: u = law(t [s], q, q', stance, x_st [m]): motor torques [N m] (MOTOR_NAMES order).
TorqueLaw = Callable[[float, np.ndarray, np.ndarray, str, float], np.ndarray]


@dataclass
class HybridState:
    """The hybrid system's state.

    Attributes:
        t_s: Time [s].
        q: Configuration (pinocchio, nq = 31).
        v: Velocity (pinocchio, nv = 30).
        stance: The foot on the floor.
        anchor: The stance sole's pose at its landing: where the constraint holds it.
        steps: Landings so far.
    """

    t_s: float
    q: np.ndarray
    v: np.ndarray
    stance: str
    anchor: pin.SE3
    steps: int = 0

    @property
    def stance_x_m(self) -> float:
        """x_st: the stance foothold along X_W [m]."""
        return float(self.anchor.translation[0])


@dataclass(frozen=True)
class Landing:
    """One impact.

    Attributes:
        t_s: Its time T_k [s].
        side: The foot that landed (the new stance foot).
        q: Configuration at the impact.
        v_minus, v_plus: Velocities before and after (Eq. 9).
        impulse: dF in R^7 (sole force [N s] and moment [N m s] in its LOCAL frame, coupling).
        kinetic_energy_minus_j, kinetic_energy_plus_j: Kinetic energy before and after [J].
        landing_sole_twist: Norm of the landed sole's twist after the impact (LOCAL; m/s and
            rad/s): zero for a plastic impact.
        sole_height_m: Height of the landed sole at the impact [m] (the switching surface's z_sw).
        phase: The old step's s at the impact.
        early: Whether the landing was a z_sw crossing before s = 1.
    """

    t_s: float
    side: str
    q: np.ndarray
    v_minus: np.ndarray
    v_plus: np.ndarray
    impulse: np.ndarray
    kinetic_energy_minus_j: float
    kinetic_energy_plus_j: float
    landing_sole_twist: float
    sole_height_m: float
    phase: float
    early: bool


@dataclass
class Trace:
    """What a run recorded, one sample per ``record_every`` steps (and the end state).

    Attributes:
        times_s, q, v, torques_nm, stance: Per sample.
        stance_x_m: x_st per sample [m].
        anchor_drift_m: Distance of the stance sole from its anchor per sample [m].
        landings: Every impact.
        evaluations: Dynamics (and torque law) evaluations spent.
    """

    times_s: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    torques_nm: list[np.ndarray] = field(default_factory=list)
    stance: list[str] = field(default_factory=list)
    stance_x_m: list[float] = field(default_factory=list)
    anchor_drift_m: list[float] = field(default_factory=list)
    landings: list[Landing] = field(default_factory=list)
    evaluations: int = 0


class HybridIntegrator:
    """Fixed-step RK4 of the full-order model under a torque law, with landings located.

    Args:
        full: The plant's full-order model (its own NaoModel: a plant is not the controller).
        gait: The gait whose θ_end ends a step (the switching surface, with z_sw).
        law: The torque law.
        dt_s: Step [s].
        baumgarte_rate_hz: Constraint stabilisation rate α [1/s] (0: none).
        event_tolerance_s: Width of the bracket the landing instant is located to [s].
    """

    def __init__(
        self,
        full: FullOrderModel,
        gait: Gait,
        law: TorqueLaw,
        dt_s: float = 1e-3,
        baumgarte_rate_hz: float = 20.0,
        event_tolerance_s: float = 1e-9,
    ):
        self.full = full
        self.gait = gait
        self.law = law
        self.dt_s = dt_s
        self.baumgarte_rate_hz = baumgarte_rate_hz
        self.event_tolerance_s = event_tolerance_s
        self.evaluations = 0

    def acceleration(self, t_s: float, q: np.ndarray, v: np.ndarray, state: HybridState) -> tuple[np.ndarray, np.ndarray]:
        """(q'', u) at (t, q, q') for the state's stance and anchor."""
        torques = self.law(t_s, q, v, state.stance, state.stance_x_m)
        dynamics = self.full.dynamics(q, v, state.stance, state.anchor, self.baumgarte_rate_hz)
        self.evaluations += 1
        return dynamics.acceleration(torques), torques

    def rk4(self, state: HybridState, h_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One RK4 step of length ``h_s`` from ``state``: (q, q', u at the step's start)."""
        model = self.full.model.model
        t, q, v = state.t_s, state.q, state.v
        a1, u1 = self.acceleration(t, q, v, state)
        v2 = v + 0.5 * h_s * a1
        q2 = pin.integrate(model, q, 0.5 * h_s * v)
        a2, _ = self.acceleration(t + 0.5 * h_s, q2, v2, state)
        v3 = v + 0.5 * h_s * a2
        q3 = pin.integrate(model, q, 0.5 * h_s * v2)
        a3, _ = self.acceleration(t + 0.5 * h_s, q3, v3, state)
        v4 = v + h_s * a3
        q4 = pin.integrate(model, q, h_s * v3)
        a4, _ = self.acceleration(t + h_s, q4, v4, state)
        q_next = pin.integrate(model, q, h_s / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4))
        v_next = v + h_s / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return q_next, v_next, u1

    def _event(self, q: np.ndarray, state: HybridState) -> LandingEvent:
        return landing_event(self.full, self.gait, q, state.stance, state.stance_x_m)

    def _locate(self, state: HybridState, event_end: LandingEvent) -> tuple[float, np.ndarray, np.ndarray, LandingEvent]:
        """The landing inside the step from ``state``: (h, q, q', event) at it (Illinois)."""
        lo, f_lo = 0.0, self._event(state.q, state).value
        hi, f_hi = self.dt_s, event_end.value
        best = None
        side = 0
        for _ in range(60):
            if hi - lo <= self.event_tolerance_s:
                break
            h = hi - f_hi * (hi - lo) / (f_hi - f_lo) if np.isfinite(f_lo) and f_hi != f_lo else 0.5 * (lo + hi)
            if not lo < h < hi:
                h = 0.5 * (lo + hi)
            q, v, _ = self.rk4(state, h)
            event = self._event(q, state)
            if event.reached:
                hi, f_hi, best = h, event.value, (h, q, v, event)
                if side == 1:
                    f_lo *= 0.5  # Illinois: halve the stale end's weight
                side = 1
            else:
                lo, f_lo = h, event.value
                if side == -1:
                    f_hi *= 0.5
                side = -1
        if best is None:
            q, v, _ = self.rk4(state, hi)
            best = (hi, q, v, self._event(q, state))
        return best

    def _impact(self, state: HybridState, event: LandingEvent) -> Landing:
        """Apply Eq. (9) at the state, switch the stance foot and re-anchor it."""
        full = self.full
        new_stance = OTHER_SIDE[state.stance]
        theta = full.base_x_m(state.q) - state.stance_x_m
        phase = (theta - self.gait.theta_start_m) / self.gait.step_length_m
        energy_minus = full.kinetic_energy_j(state.q, state.v)
        v_plus, impulse = reset_map(full.model, state.q, state.v, new_stance)
        full.model.forward_kinematics(state.q)
        landed = full.sole_pose(new_stance)
        landed_twist = full.model.frame_jacobian(state.q, SOLE_FRAMES[new_stance], pin.LOCAL) @ v_plus
        landing = Landing(
            t_s=state.t_s,
            side=new_stance,
            q=state.q.copy(),
            v_minus=state.v.copy(),
            v_plus=v_plus,
            impulse=impulse,
            kinetic_energy_minus_j=energy_minus,
            kinetic_energy_plus_j=full.kinetic_energy_j(state.q, v_plus),
            landing_sole_twist=float(np.linalg.norm(landed_twist)),
            sole_height_m=float(landed.translation[2]),
            phase=float(phase),
            early=event.phase_end < 0.0,
        )
        state.v = v_plus
        state.stance = new_stance
        state.anchor = landed
        state.steps += 1
        return landing

    def _record(self, trace: Trace, state: HybridState, torques: np.ndarray) -> None:
        self.full.model.forward_kinematics(state.q)
        drift = float(np.linalg.norm(self.full.sole_pose(state.stance).translation - state.anchor.translation))
        trace.times_s.append(state.t_s)
        trace.q.append(state.q.copy())
        trace.v.append(state.v.copy())
        trace.torques_nm.append(np.array(torques, dtype=float))
        trace.stance.append(state.stance)
        trace.stance_x_m.append(state.stance_x_m)
        trace.anchor_drift_m.append(drift)

    def run(
        self,
        state: HybridState,
        duration_s: float,
        record_every: int = 1,
        progress: Callable[[float], None] | None = None,
    ) -> Trace:
        """Integrate ``state`` in place for ``duration_s`` [s]; returns the trace."""
        trace = Trace()
        end_s = state.t_s + duration_s
        steps = int(round(duration_s / self.dt_s))
        start_evaluations = self.evaluations
        for k in range(steps):
            h = min(self.dt_s, end_s - state.t_s)
            if h <= 0.0:
                break
            q, v, torques = self.rk4(state, h)
            if k % record_every == 0:
                self._record(trace, state, torques)
            event = self._event(q, state)
            if event.reached and h == self.dt_s:
                h_land, q, v, event = self._locate(state, event)
                state.t_s, state.q, state.v = state.t_s + h_land, q, v
                trace.landings.append(self._impact(state, event))
                # finish the step's remainder on the new stance foot
                rest = h - h_land
                if rest > self.event_tolerance_s:
                    state.q, state.v, _ = self.rk4(state, rest)
                    state.t_s += rest
            else:
                state.t_s, state.q, state.v = state.t_s + h, q, v
            if progress is not None and k % 200 == 0:
                progress(k / steps)
        self._record(trace, state, self.law(state.t_s, state.q, state.v, state.stance, state.stance_x_m))
        trace.evaluations = self.evaluations - start_evaluations
        return trace
