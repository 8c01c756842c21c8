"""Integration of the hybrid full-order model: fixed-step Runge-Kutta of order 8 with
located landings.

Each step is one step of Dormand and Prince's 12-stage, 8th-order explicit Runge-Kutta
method (the 8th-order solution of DOP853: Hairer, Nørsett and Wanner, Solving Ordinary
Differential Equations I, 2nd ed., Section II.10) on (q, q') under the torque law, which is
evaluated at every stage: the controller is a continuous-time one, as the paper's Eq. (15).

Why order 8: the closed loop keeps the output error at zero only in continuous time. A
method of order p leaves a local error ~h^(p+1) in q each step, which the loop sees as
output error and holds at a level where its decay (22 1/s) balances it. Classical RK4 at
2 ms held |x| at ~1e-8 and handed that to every impact (the post-impact errors sat at 2e-8,
16 times less per halving of the step); at order 8 and 8 ms the truncation is below the
float64 floor (~1e-13) for fewer evaluations per second (12 per 8 ms against 4 per 2 ms).

The free-flyer's configuration lives on SE(3), where adding stage velocities is not
integrating them (it makes any method second order on the torso's pose): the stages are
taken in tangent coordinates θ at the step's start, q = q0 ⊕ θ, with θ' = J_r(θ)^-1 q'
(pinocchio's ``dIntegrate``), an ODE in a vector space that the method integrates to its
full order.

A step that ends past the switching surface (:func:`nao_lab.sim.full_order.landing_event`)
is redone with a shorter step found by the Illinois method (a safeguarded secant) until the
event function is zero to its rounding (or the bracket is narrower than
``event_tolerance_s``); the impact (Eq. 9) is applied there and the other foot becomes the
stance foot, anchored where it landed.

Constraint drift: the integration does not keep J q' = 0 and the sole's pose exactly; the
Baumgarte term of :meth:`FullOrderModel.dynamics` (rate ``baumgarte_rate_hz``) pulls the
state back to the constraints, and the reset map restores J q'+ = 0 at every landing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from nao_lab.gait.gait import Gait
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.nao_model import SOLE_FRAMES
from nao_lab.model.pin import pin
from nao_lab.sim.full_order import FullOrderModel, LandingEvent, landing_event


def _dop853_tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, b, c) of the 12 stages of DOP853's 8th-order solution (b is its 13th row of A)."""
    a = np.zeros((12, 12))
    rows = {
        1: {0: 5.26001519587677318785587544488e-2},
        2: {0: 1.97250569845378994544595329183e-2, 1: 5.91751709536136983633785987549e-2},
        3: {0: 2.95875854768068491816892993775e-2, 2: 8.87627564304205475450678981324e-2},
        4: {0: 2.41365134159266685502369798665e-1, 2: -8.84549479328286085344864962717e-1, 3: 9.24834003261792003115737966543e-1},
        5: {0: 3.7037037037037037037037037037e-2, 3: 1.70828608729473871279604482173e-1, 4: 1.25467687566822425016691814123e-1},
        6: {0: 3.7109375e-2, 3: 1.70252211019544039314978060272e-1, 4: 6.02165389804559606850219397283e-2, 5: -1.7578125e-2},
        7: {
            0: 3.70920001185047927108779319836e-2,
            3: 1.70383925712239993810214054705e-1,
            4: 1.07262030446373284651809199168e-1,
            5: -1.53194377486244017527936158236e-2,
            6: 8.27378916381402288758473766002e-3,
        },
        8: {
            0: 6.24110958716075717114429577812e-1,
            3: -3.36089262944694129406857109825,
            4: -8.68219346841726006818189891453e-1,
            5: 2.75920996994467083049415600797e1,
            6: 2.01540675504778934086186788979e1,
            7: -4.34898841810699588477366255144e1,
        },
        9: {
            0: 4.77662536438264365890433908527e-1,
            3: -2.48811461997166764192642586468,
            4: -5.90290826836842996371446475743e-1,
            5: 2.12300514481811942347288949897e1,
            6: 1.52792336328824235832596922938e1,
            7: -3.32882109689848629194453265587e1,
            8: -2.03312017085086261358222928593e-2,
        },
        10: {
            0: -9.3714243008598732571704021658e-1,
            3: 5.18637242884406370830023853209,
            4: 1.09143734899672957818500254654,
            5: -8.14978701074692612513997267357,
            6: -1.85200656599969598641566180701e1,
            7: 2.27394870993505042818970056734e1,
            8: 2.49360555267965238987089396762,
            9: -3.0467644718982195003823669022,
        },
        11: {
            0: 2.27331014751653820792359768449,
            3: -1.05344954667372501984066689879e1,
            4: -2.00087205822486249909675718444,
            5: -1.79589318631187989172765950534e1,
            6: 2.79488845294199600508499808837e1,
            7: -2.85899827713502369474065508674,
            8: -8.87285693353062954433549289258,
            9: 1.23605671757943030647266201528e1,
            10: 6.43392746015763530355970484046e-1,
        },
    }
    for i, row in rows.items():
        for j, value in row.items():
            a[i, j] = value
    b = np.zeros(12)
    for j, value in {
        0: 5.42937341165687622380535766363e-2,
        5: 4.45031289275240888144113950566,
        6: 1.89151789931450038304281599044,
        7: -5.8012039600105847814672114227,
        8: 3.1116436695781989440891606237e-1,
        9: -1.52160949662516078556178806805e-1,
        10: 2.01365400804030348374776537501e-1,
        11: 4.47106157277725905176885569043e-2,
    }.items():
        b[j] = value
    # the node of a stage is its row sum (these coefficients satisfy it to rounding)
    return a, b, a.sum(axis=1)


#: The Runge-Kutta matrix, weights and nodes of every step.
RK_MATRIX, RK_WEIGHTS, RK_NODES = _dop853_tableau()
#: The method's order: the local error is O(h^(RK_ORDER + 1)).
RK_ORDER = 8
#: The free-flyer's (the torso's) velocity coordinates: pinocchio's first joint.
_BASE_V = slice(0, 6)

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
        broke_off_s: When the run stopped early because its dynamics could not be evaluated
            (a singular constraint or inertia: the model left the domain it is valid in, as a
            walk whose torques are saturated may) [s]; None: it ran to its end.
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
    broke_off_s: float | None = None


def _phase_end(event: LandingEvent) -> float:
    return event.phase_end


def _early_contact(event: LandingEvent) -> float:
    return event.early_contact


class HybridIntegrator:
    """Fixed-step Runge-Kutta (order 8) of the full-order model under a torque law, with
    landings located.

    Args:
        full: The plant's full-order model (its own NaoModel: a plant is not the controller).
        gait: The gait whose θ_end ends a step (the switching surface, with z_sw).
        law: The torque law.
        dt_s: Step [s].
        baumgarte_rate_hz: Constraint stabilisation rate α [1/s] (0: none).
        event_tolerance_s: Bracket width at which the landing search stops even when the
            event function is not yet within its rounding [s].
    """

    def __init__(
        self,
        full: FullOrderModel,
        gait: Gait,
        law: TorqueLaw,
        dt_s: float = 8e-3,
        baumgarte_rate_hz: float = 20.0,
        event_tolerance_s: float = 1e-15,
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

    def _tangent_rate(self, q0: np.ndarray, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
        """θ' for q = q0 ⊕ θ moving at q' = v: J_r(θ)^-1 v on the free-flyer, v on the joints
        (whose block of dIntegrate is the identity)."""
        jacobian = pin.dIntegrate(self.full.model.model, q0, theta, pin.ARG1)
        rate = v.copy()
        rate[_BASE_V] = np.linalg.solve(jacobian[_BASE_V, _BASE_V], v[_BASE_V])
        return rate

    def step(self, state: HybridState, h_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One Runge-Kutta step of length ``h_s`` from ``state``: (q, q', u at the step's start)."""
        model = self.full.model.model
        t, q0, v0 = state.t_s, state.q, state.v
        stages = len(RK_WEIGHTS)
        rates = np.empty((stages, model.nv))  # θ' per stage
        accelerations = np.empty((stages, model.nv))
        accelerations[0], u0 = self.acceleration(t, q0, v0, state)
        rates[0] = v0  # θ = 0: J_r = I
        for i in range(1, stages):
            weights = h_s * RK_MATRIX[i, :i]
            theta = weights @ rates[:i]
            q, v = pin.integrate(model, q0, theta), v0 + weights @ accelerations[:i]
            accelerations[i], _ = self.acceleration(t + RK_NODES[i] * h_s, q, v, state)
            rates[i] = self._tangent_rate(q0, theta, v)
        q_next = pin.integrate(model, q0, h_s * (RK_WEIGHTS @ rates))
        v_next = v0 + h_s * (RK_WEIGHTS @ accelerations)
        return q_next, v_next, u0

    def _event(self, q: np.ndarray, state: HybridState) -> LandingEvent:
        return landing_event(self.full, self.gait, q, state.stance, state.stance_x_m)

    def _locate(self, state: HybridState, event_end: LandingEvent) -> tuple[float, np.ndarray, np.ndarray, LandingEvent]:
        """The landing inside the step from ``state``: (h, q, q', event) at it.

        Each switching-surface function the step's end is past is searched on its own (their
        max has a kink: near s = 1 the early-contact one sits at -STRIKE_DEPTH_M while the
        phase one crosses, which stalls a secant on the max); the earlier zero is the landing.
        """
        parts = [part for part in (_phase_end, _early_contact) if part(event_end) >= 0.0]
        return min((self._root(state, part, part(event_end)) for part in parts), key=lambda found: found[0])

    def _root(self, state: HybridState, part: Callable[[LandingEvent], float], f_end: float) -> tuple[float, np.ndarray, np.ndarray, LandingEvent]:
        """The zero of ``part`` inside the step from ``state`` by the Illinois method.

        It ends at the first state where the function is zero to its rounding, on either side:
        D(t, 0) moves by L_Dt (~5 1/s) times the error in the landing time, and near the zero
        the function's sign is rounding, which would stall the bracket at one end.
        """
        lo, f_lo = 0.0, part(self._event(state.q, state))
        hi, f_hi = self.dt_s, f_end
        best = None
        side = 0
        for _ in range(60):
            if hi - lo <= self.event_tolerance_s:
                break
            h = hi - f_hi * (hi - lo) / (f_hi - f_lo) if np.isfinite(f_lo) and f_hi != f_lo else 0.5 * (lo + hi)
            if not lo < h < hi:
                h = 0.5 * (lo + hi)
            q, v, _ = self.step(state, h)
            event = self._event(q, state)
            value = part(event)
            if abs(value) <= event.resolution:
                best = (h, q, v, event)
                break
            if value >= 0.0:
                hi, f_hi, best = h, value, (h, q, v, event)
                if side == 1:
                    f_lo *= 0.5  # Illinois: halve the stale end's weight
                side = 1
            else:
                lo, f_lo = h, value
                if side == -1:
                    f_hi *= 0.5
                side = -1
        if best is None:
            q, v, _ = self.step(state, hi)
            best = (hi, q, v, self._event(q, state))
        return best

    def _impact(self, state: HybridState, event: LandingEvent) -> Landing:
        """Apply Eq. (9) at the state, switch the stance foot and re-anchor it."""
        full = self.full
        new_stance = OTHER_SIDE[state.stance]
        theta = full.base_x_m(state.q) - state.stance_x_m
        phase = (theta - self.gait.theta_start_m) / self.gait.step_length_m
        energy_minus = full.kinetic_energy_j(state.q, state.v)
        v_plus, impulse = full.impact(state.q, state.v, new_stance)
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
            early=event.early_contact > event.phase_end,  # which function's zero the landing is
        )
        state.v = v_plus
        state.stance = new_stance
        state.anchor = landed
        state.steps += 1
        return landing

    def _record(self, trace: Trace, state: HybridState, torques: np.ndarray) -> None:
        self.full.model.forward_kinematics(state.q)
        sole = self.full.sole_pose(state.stance)  # .translation views it: keep it alive
        drift = float(np.linalg.norm(sole.translation - state.anchor.translation))
        trace.times_s.append(state.t_s)
        trace.q.append(state.q.copy())
        trace.v.append(state.v.copy())
        trace.torques_nm.append(np.array(torques, dtype=float))
        trace.stance.append(state.stance)
        trace.stance_x_m.append(state.stance_x_m)
        trace.anchor_drift_m.append(drift)

    def _advance(self, state: HybridState, h: float, trace: Trace, record: bool) -> None:
        """One step of ``h`` [s] in place, a landing within it located and applied."""
        q, v, torques = self.step(state, h)
        if record:
            self._record(trace, state, torques)
        event = self._event(q, state)
        if event.reached and h == self.dt_s:
            h_land, q, v, event = self._locate(state, event)
            state.t_s, state.q, state.v = state.t_s + h_land, q, v
            trace.landings.append(self._impact(state, event))
            # finish the step's remainder on the new stance foot
            rest = h - h_land
            if rest > self.event_tolerance_s:
                state.q, state.v, _ = self.step(state, rest)
                state.t_s += rest
        else:
            state.t_s, state.q, state.v = state.t_s + h, q, v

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
            try:
                self._advance(state, h, trace, record=k % record_every == 0)
            except np.linalg.LinAlgError:
                trace.broke_off_s = state.t_s
                break
            if progress is not None and k % 200 == 0:
                progress(k / steps)
        if trace.broke_off_s is None:
            self._record(trace, state, self.law(state.t_s, state.q, state.v, state.stance, state.stance_x_m))
        trace.evaluations = self.evaluations - start_evaluations
        return trace
