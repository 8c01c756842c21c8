"""The NAOqi backend: a real NAO (or any NAOqi peer, such as ``nao-lab fake-naoqi``) over qi.

The lab streams joint targets q_d to NAO's own joint controller (the paper's position-only
control). This backend reads measured angles with ``ALMotion.getAngles(names, True)`` and
sends targets every control tick with ``ALMotion.setAngles`` (or, optionally, with DCM timed
commands). Every qi call runs under a deadline; a failed or late call raises
:class:`RobotConnectionError` with the reason, so the trial aborts. Every call's latency is
recorded for the trial log.

Safety policy at this boundary (the hardware edge clamps rather than raises mid-step):

- targets are clamped to the joint limits of the parameter table, NaN targets are dropped
  (the joint keeps its previous target), both with a rate-limited warning;
- LHipYawPitch and RHipYawPitch are one motor: both are always sent, equal, and
  LHipYawPitch wins (as on the robot) when both are given;
- raising stiffness (the start of a trial) is refused while a joint is 'hot' or worse;
- closing never changes stiffness: a standing robot stays stiff. Only :meth:`NaoqiRobot.rest`
  lowers it, on explicit request.

The backend is in parts, one concept each: the session (:mod:`nao_lab.naoqi.session`: the qi
link, calls under deadlines, events), the sensor reads (:mod:`nao_lab.naoqi.sensors`), the
target policy and the command modes (:mod:`nao_lab.naoqi.commands`), the readiness checks and
the monitor (:mod:`nao_lab.naoqi.readiness`); :class:`NaoqiRobot` here holds them.

qi is imported when the backend connects, never at import.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np

from nao_lab.clock import Clock, MonotonicClock
from nao_lab.errors import ConfigError, RobotConnectionError
from nao_lab.model.joints import JOINT_NAMES, LEG_JOINTS
from nao_lab.model.params import robot_params
from nao_lab.naoqi import names as names_
from nao_lab.naoqi import readiness
from nao_lab.naoqi.calls import LatencySummary, NaoqiCallRecord
from nao_lab.naoqi.commands import COMMAND_MODES, CommandSender, TargetPolicy
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.naoqi.sensors import SensorReads
from nao_lab.naoqi.session import SLOW_CALL_DEADLINE_S, NaoqiSession, is_number, validate_naoqi_url
from nao_lab.naoqi.wire import WORLD_SERVICE, RemoteWorldState, clock_offset_ns
from nao_lab.robot.robot import Capabilities, JointState, Robot, RobotEvent, RobotInfo, RobotLink

_LOG = logging.getLogger(__name__)


class NaoqiRobot(Robot, RobotLink):
    """A NAO driven over NAOqi with the qi SDK.

    Args:
        url: NAOqi address, ``tcp://HOST:PORT`` (a robot listens on port 9559).
        fraction_max_speed: ALMotion.setAngles speed, a fraction (0, 1] of each joint's
            maximum speed, that bounds how fast a joint moves toward a streamed target. 1
            lets NAO follow the gait's own joint speeds.
        command_mode: "almotion" (ALMotion.setAngles each tick) or "dcm" (DCM timed
            commands, linearly interpolated by the DCM every 10 ms).
        call_deadline_s: A control-loop reply (the sensors, a command) later than this
            misses its deadline [s]; about one control period.
        max_missed_deadlines: Control ticks in a row with a missed deadline before the link
            counts as lost (:class:`RobotConnectionError`).
        connect_timeout_s: Time allowed to connect and to find ALMotion [s].
        posture_timeout_s: Deadline of the blocking posture calls (wakeUp, goToPosture, rest) [s].
        posture_speed: Speed fraction (0, 1] of goToPosture.
        dcm_delay_s: How far in the future DCM commands are timed [s]; more than a DCM cycle.
        robot_version: Parameter table ("V6" or "V5") whose joint limits clamp the targets.
        clock: The run's clock; stamps joint states, events and call records. A
            MonotonicClock when None.
        monitor_period_s: How often a background thread re-reads the joint temperatures and
            the battery [s]; 0 disables it.
        disable_autonomous_life: Whether :meth:`wake_up` turns Autonomous Life off, which
            would otherwise move joints on its own.
        min_battery_percent: ``stand(start=True)`` refuses to start below this charge [%].

    Raises:
        ConfigError: An argument is out of range.
    """

    #: a NAO's sensors (a peer that does not simulate the FSR gives totals too small to
    #: count, see nao_lab.estimation.weight_shift; one without the sensors' keys reads None)
    capabilities = Capabilities(foot_contact=True, inertial_unit=True, temperatures=True)

    def __init__(
        self,
        url: str = names_.DEFAULT_URL,
        *,
        fraction_max_speed: float = 1.0,
        command_mode: str = "almotion",
        call_deadline_s: float = 0.020,
        max_missed_deadlines: int = 25,
        connect_timeout_s: float = 3.0,
        posture_timeout_s: float = 20.0,
        posture_speed: float = 0.5,
        dcm_delay_s: float = 0.020,
        robot_version: str = "V6",
        clock: Clock | None = None,
        monitor_period_s: float = 1.0,
        disable_autonomous_life: bool = True,
        min_battery_percent: float = 20.0,
    ):
        validate_naoqi_url(url)
        if not 0.0 < fraction_max_speed <= 1.0:
            raise ConfigError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}", field="naoqi.fraction_max_speed")
        if command_mode not in COMMAND_MODES:
            raise ConfigError(f"unknown command mode '{command_mode}'; choose one of {', '.join(COMMAND_MODES)}", field="naoqi.mode")
        for field_name, value in (
            ("call_deadline_s", call_deadline_s),
            ("connect_timeout_s", connect_timeout_s),
            ("posture_timeout_s", posture_timeout_s),
            ("dcm_delay_s", dcm_delay_s),
        ):
            if not value > 0.0:
                raise ConfigError(f"{field_name} must be positive, got {value}", field=f"naoqi.{field_name}")
        if int(max_missed_deadlines) < 1:
            raise ConfigError(f"max_missed_deadlines must be >= 1, got {max_missed_deadlines}", field="naoqi.max_missed_deadlines")
        if not 0.0 < posture_speed <= 1.0:
            raise ConfigError(f"posture_speed must be in (0, 1], got {posture_speed}", field="naoqi.posture_speed")
        if monitor_period_s < 0.0:
            raise ConfigError(f"monitor_period_s must be >= 0, got {monitor_period_s}", field="naoqi.monitor_period_s")
        params = robot_params(robot_version)
        self.url = url
        self.fraction_max_speed = float(fraction_max_speed)
        self.command_mode = command_mode
        self.call_deadline_s = float(call_deadline_s)
        self.max_missed_deadlines = int(max_missed_deadlines)
        self.connect_timeout_s = float(connect_timeout_s)
        self.posture_timeout_s = float(posture_timeout_s)
        self.posture_speed = float(posture_speed)
        self.dcm_delay_s = float(dcm_delay_s)
        self.monitor_period_s = float(monitor_period_s)
        self.disable_autonomous_life = disable_autonomous_life
        self.min_battery_percent = float(min_battery_percent)
        self._clock_ns = (clock if clock is not None else MonotonicClock()).now_ns
        self._joint_names: tuple[str, ...] = JOINT_NAMES
        self._session = NaoqiSession(url, self.call_deadline_s, self.connect_timeout_s, self._clock_ns)
        self._policy = TargetPolicy(self._joint_names, params)
        self._commands = CommandSender(self._session, self._joint_names, command_mode, self.fraction_max_speed, self.dcm_delay_s, self._latest_positions_rad)
        self._sensors = SensorReads(self._session, self._joint_names, self._commands, self.max_missed_deadlines)
        self._monitor = readiness.HealthMonitor(self._session, self._joint_names, self.monitor_period_s)

    # ----------------------------------------------------------------- link

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 24 NAOqi joint names this backend reads and commands (hands excluded)."""
        return self._joint_names

    @property
    def connected(self) -> bool:
        """Whether the link is open and not lost."""
        return self._session.connected

    @property
    def battery_percent(self) -> float | None:
        """The battery charge [%] as the monitor last read it, or None."""
        return self._monitor.battery_percent

    @property
    def clamped_count(self) -> int:
        """Targets clamped to the joint limits so far."""
        return self._policy.clamped_count

    @property
    def nan_count(self) -> int:
        """Non-finite targets dropped so far."""
        return self._policy.nan_count

    def connect(self) -> None:
        """Connect to NAOqi, find its services and subscribe to the fall manager's events.

        Raises:
            MissingDependencyError: qi is not installed.
            RobotConnectionError: NAOqi does not answer within the connect timeout, or the
                peer has no ALMotion (or no DCM in "dcm" mode).
        """
        if self._session.is_open:
            return
        timeout_ms = self._session.open()
        try:
            self._session.find_services(timeout_ms, dcm_needed=self.command_mode == "dcm")
            self._session.subscribe()
            self._commands.prepare()
            self._sensors.choose()
            self._monitor.start()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Unsubscribe and close the session. Idempotent; never changes stiffness."""
        if not self._session.is_open:
            return
        self._session.closing = True
        self._monitor.stop()
        self._commands.collect()
        sends, reads = self._commands.sends, self._sensors.reads
        for call in [*sends, *(c for pair in reads for c in pair if c is not None)]:
            self._session.record_in_flight(call, ok=False)
        sends.clear()
        reads.clear()
        self._session.close()

    # ----------------------------------------------------------------- calls

    def drain_call_records(self) -> list[NaoqiCallRecord]:
        """The qi calls made since the last drain, oldest first (for the trial log)."""
        return self._session.drain_call_records()

    def call_latencies_s(self, method: str) -> np.ndarray:
        """Latencies [s] of the recent calls of ``method`` ("ALMotion.setAngles", ...)."""
        return self._session.call_latencies_s(method)

    def latency_summary(self) -> dict[str, LatencySummary]:
        """Latency statistics per qi method, over the recent calls."""
        return self._session.latency_summary()

    # ----------------------------------------------------------------- joints

    @property
    def reads_body_sensors(self) -> bool:
        """Whether joint states carry the inertial unit's angles and the FSR totals."""
        return self._sensors.reads_body_sensors

    def request_state(self) -> None:
        """Start reading the sensors now, for the next :meth:`read`.

        The trial calls it a few milliseconds before each tick, so that the tick collects a
        reply that has already arrived. Never waits.
        """
        self._sensors.request()

    def read(self, stiffness: bool = False) -> JointState:
        """The newest sensor reading: joints, and the inertial unit and FSR when the peer has them.

        It collects the read started by :meth:`request_state` (or starts one), waiting at
        most ``READ_WAIT_S`` for it; a reply not there yet leaves the previous reading in
        place and is used by a later tick. A tick at which a read or a command has waited
        past ``call_deadline_s`` counts a missed deadline; ``max_missed_deadlines`` ticks in
        a row abort.
        The stamp is the midpoint between request and reply: the best estimate of when the
        robot read its sensors without a shared clock.

        With ``stiffness``, the legs' lowest stiffness too, from a further (blocking) call
        (:meth:`read_stiffness`).

        Raises:
            RobotConnectionError: The link is lost, a reply is an error, or too many
                deadlines were missed in a row.
        """
        reading = self._sensors.read()
        return dataclasses.replace(reading, stiffness=self.read_stiffness()) if stiffness else reading

    def _latest_positions_rad(self) -> np.ndarray | None:
        latest = self._sensors.latest
        return None if latest is None else latest.positions_rad

    def sanitize_targets(self, names: tuple[str, ...], positions_rad: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
        """The command that would be sent for these targets: NaN-free, clamped, hips equal.

        Args:
            names: NAOqi joint names.
            positions_rad: Targets [rad], in the order of ``names``.

        Returns:
            Names and finite, clamped targets [rad]; NaN targets are dropped, and when either
            HipYawPitch is present both are, with LHipYawPitch's value if it is finite.

        Raises:
            UnknownJointError: A name is not one of :attr:`joint_names`.
            ValueError: ``names`` and ``positions_rad`` differ in length.
        """
        return self._policy.sanitize(names, positions_rad)

    def command(self, names: tuple[str, ...] = (), positions_rad: np.ndarray | tuple = (), *, stiffness: float | None = None, ramp_s: float = 0.0) -> None:
        """Send joint targets [rad]: clamped, NaN-free, hips equal (see :meth:`sanitize_targets`).

        The command is sent without waiting for its reply; the reply is collected on a later
        tick (see :meth:`read`). A ``stiffness`` ramp comes first, and blocks (see
        :meth:`set_stiffness`).

        Raises:
            RobotConnectionError: The link is lost, or an earlier command was rejected.
            UnknownJointError: A name is not a NAOqi joint name this backend commands.
        """
        if stiffness is not None:
            self.set_stiffness(stiffness, ramp_s)
        if not names:
            return
        out_names, values = self.sanitize_targets(tuple(names), positions_rad)
        if not out_names:
            return
        self._commands.send(out_names, values)

    def last_sent_targets_rad(self) -> np.ndarray | None:
        """The last target sent per joint [rad] (NaN for joints never commanded), or None."""
        return self._commands.last_sent_rad()

    # ----------------------------------------------------------------- stiffness and posture

    def set_stiffness(self, stiffness: float, duration_s: float) -> None:
        """Ramp the whole body's stiffness with ``ALMotion.stiffnessInterpolation`` (blocking).

        Raising stiffness starts a trial, so it is refused while a joint is 'hot' or worse.

        Raises:
            ConfigError: ``stiffness`` is outside [0, 1] or ``duration_s`` is negative.
            HotJointError: A joint is 'hot' or worse and stiffness would rise.
            RobotConnectionError: The call failed or missed its deadline.
        """
        if not 0.0 <= stiffness <= 1.0:
            raise ConfigError(f"stiffness must be in [0, 1], got {stiffness}", field="stiffness")
        if not duration_s >= 0.0:
            raise ConfigError(f"stiffness ramp duration must be >= 0 s, got {duration_s}", field="duration_s")
        if stiffness > 0.0:
            self.check_temperatures()
        self._session.call(
            "ALMotion",
            "stiffnessInterpolation",
            "Body",
            float(stiffness),
            float(duration_s),
            deadline_s=duration_s + max(1.0, self.call_deadline_s),
        )

    def read_stiffness(self) -> float | None:
        """The legs' lowest stiffness, from ``ALMotion.getStiffnesses``; None when the peer
        cannot tell (it has no such method, or answers no numbers).

        Raises:
            RobotConnectionError: The link is lost.
        """
        names = list(LEG_JOINTS["left"] + LEG_JOINTS["right"])
        try:
            values = self._session.call("ALMotion", "getStiffnesses", names, deadline_s=SLOW_CALL_DEADLINE_S)
        except RobotConnectionError as error:
            if self._session.lost:
                raise
            _LOG.warning("cannot read the stiffness from NAOqi: %s", error)
            return None
        numbers = [float(v) for v in values or () if is_number(v)]
        return min(numbers) if numbers else None

    def wake_up(self) -> None:
        """Prepare for a trial: check temperatures, turn Autonomous Life off, ``ALMotion.wakeUp``.

        wakeUp ramps stiffness on and goes to a standing posture if needed.

        Raises:
            HotJointError: A joint is 'hot' or worse.
            RobotConnectionError: A call failed or missed its deadline.
        """
        self.check_temperatures()
        self._wake()

    def _wake(self) -> None:
        """Autonomous Life off (when asked), then ``ALMotion.wakeUp``; no checks."""
        if self.disable_autonomous_life and self._session.has("ALAutonomousLife"):
            if self._session.call("ALAutonomousLife", "getState", deadline_s=self.posture_timeout_s) != "disabled":
                self._session.call("ALAutonomousLife", "setState", "disabled", deadline_s=self.posture_timeout_s)
        self._session.call("ALMotion", "wakeUp", deadline_s=self.posture_timeout_s)

    def _start(self) -> list[str]:
        """:meth:`stand`'s ``start``: the checks, then wake-up and StandInit."""
        report = self.check_ready()
        self._wake()  # the temperatures were just checked
        report.append("Autonomous Life off, woken up (stiffness on)" if self.disable_autonomous_life else "woken up (stiffness on)")
        family = self.posture_family()
        if family == "Standing":
            # whether both soles are down is the trial's to tell, from the sensors
            report.append("ALRobotPosture's posture family: Standing")
        elif self._session.has("ALRobotPosture"):
            self.go_to_stand_init()
            report.append(f"posture family was {family}: went to {names_.STAND_POSTURE}")
        else:
            report.append("no ALRobotPosture: the robot stays in the posture wakeUp left it in")
        return report

    def go_to_stand_init(self) -> None:
        """``ALRobotPosture.goToPosture("StandInit", posture_speed)`` (blocking).

        Raises:
            RobotConnectionError: The call failed, or the posture was not reached.
        """
        reached = self._session.call("ALRobotPosture", "goToPosture", names_.STAND_POSTURE, self.posture_speed, deadline_s=self.posture_timeout_s)
        if reached is False:
            raise RobotConnectionError(f"ALRobotPosture could not reach {names_.STAND_POSTURE}", self.url)

    def stand(self, start: bool = False) -> list[str]:
        """Go to the StandInit posture with stiffness on (the safe stop).

        Uses ``ALRobotPosture.goToPosture`` when the peer has it, ``ALMotion.wakeUp`` otherwise.
        With ``start``, a real NAO's start instead: its checks, Autonomous Life off, wake up,
        StandInit if not standing; nothing moves before the checks pass (:meth:`check_ready`).

        Raises:
            HotJointError, RobotNotReadyError: (``start``) A check failed; the message says what to do.
            RobotConnectionError: The call failed, missed its deadline, or the posture was not reached.
        """
        if start:
            return self._start()
        if self._session.has("ALRobotPosture"):
            self.go_to_stand_init()
            return [f"went to {names_.STAND_POSTURE}"]
        self._session.call("ALMotion", "wakeUp", deadline_s=self.posture_timeout_s)
        return ["no ALRobotPosture: woken up (stiffness on)"]

    def rest(self) -> None:
        """Crouch and turn stiffness off (``ALMotion.rest``). Only on explicit request."""
        self._session.call("ALMotion", "rest", deadline_s=self.posture_timeout_s)

    # ----------------------------------------------------------------- readiness, info and events

    def read_temperatures(self) -> tuple[dict[str, float], dict[str, int]]:
        """Joint temperatures [deg C] and temperature states (0 regular .. 3 critically hot).

        Both are empty when the peer has no ALMemory.
        """
        return readiness.read_temperatures(self._session, self._joint_names)

    def check_temperatures(self) -> None:
        """Refuse to start while a joint is 'hot' or worse.

        Raises:
            HotJointError: Naming the hottest joint (and listing the others that are hot).
        """
        readiness.check_temperatures(self._session, self._joint_names)

    def info(self) -> RobotInfo:
        """Body ID, NAOqi version, battery and joint temperatures, for the trial metadata.

        Items the peer cannot tell are "unknown" (or None / empty).
        """
        deadline_s = SLOW_CALL_DEADLINE_S
        body_id = "unknown"
        version = "unknown"
        battery_percent: float | None = None
        if self._session.has("ALMemory"):
            try:
                body_id = str(self._session.call("ALMemory", "getData", names_.BODY_ID_KEY, deadline_s=deadline_s))
            except RobotConnectionError as error:
                if self._session.lost:
                    raise
                _LOG.info("body ID unavailable: %s", error)
        if self._session.has("ALSystem"):
            version = str(self._session.call("ALSystem", "systemVersion", deadline_s=deadline_s))
        battery_percent = readiness.read_battery_percent(self._session)
        temperatures_c, states = self.read_temperatures()
        return RobotInfo(
            backend="naoqi",
            body_id=body_id,
            version=version,
            battery_percent=battery_percent,
            temperatures_c=temperatures_c,
            temperature_states=states,
            fall_manager_on=self.fall_manager_enabled(),
            emulated=self._session.emulated,
            landing=self.landing,
        )

    def fall_manager_enabled(self) -> bool | None:
        """Whether NAO's fall manager is on (``ALMotion.getFallManagerEnabled``); None when the
        peer cannot tell."""
        return readiness.fall_manager_enabled(self._session)

    def check_ready(self) -> list[str]:
        """The start-up checks, before anything moves: joint temperatures, battery, fall manager.

        Returns:
            What was checked, one line each (for the trial's log).

        Raises:
            HotJointError: A joint is 'hot' or worse.
            RobotNotReadyError: The battery is below :attr:`min_battery_percent` or the fall
                manager is off; the message says what to do.
        """
        return readiness.check_ready(self._session, self._joint_names, self.min_battery_percent)

    def posture_family(self) -> str:
        """``ALRobotPosture.getPostureFamily()`` ("Standing", "Sitting", ...), "Unknown" without it."""
        return readiness.posture_family(self._session)

    def events(self) -> list[RobotEvent]:
        """Fall-manager events, a lost link, and joints turning hot, since the last call.

        Never calls the robot: the temperatures are read by a background monitor.
        """
        return self._session.events()

    def emulator_world(self) -> RemoteWorldState | None:
        """The emulator's ground truth (its ``NaoLabWorld`` service), or None on a real robot.

        Not part of the Robot interface: the trial's wiring offers it as the optional
        ground-truth provider (:class:`nao_lab.world.GroundTruth`).
        """
        if not self._session.has(WORLD_SERVICE):
            return None
        # the emulator's clock against the trial's, once: its states come restamped on the trial's
        offset_ns = clock_offset_ns(lambda: self._session.call(WORLD_SERVICE, "clockNs", deadline_s=SLOW_CALL_DEADLINE_S), self._clock_ns)
        return RemoteWorldState(
            lambda: self._session.start_call(WORLD_SERVICE, "worldState"),
            lambda: self._session.call(WORLD_SERVICE, "worldState", deadline_s=SLOW_CALL_DEADLINE_S),
            self._session.record_in_flight,
            offset_ns,
        )


def make_naoqi_robot(url: str = names_.DEFAULT_URL, **options: Any) -> NaoqiRobot:
    """Build (not connect) the NAOqi backend for ``--robot naoqi --naoqi-url URL``.

    Args:
        url: NAOqi address ``tcp://HOST:PORT``.
        **options: Keyword arguments of :class:`NaoqiRobot` (fraction_max_speed,
            command_mode, call_deadline_s, connect_timeout_s, ...).

    Raises:
        ConfigError: The address or an option is invalid.
        MissingDependencyError: qi is not installed (checked here so that the CLI fails
            before anything else starts).
    """
    load_qi()
    return NaoqiRobot(url, **options)
