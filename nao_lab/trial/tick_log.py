"""What a trial writes to its log, tick by tick: the robot's readings and the truth, the
frames' detections, the estimate, the controller's outputs and status, and the events; each
message also to the live Foxglove view when one is served.

A failed log never raises here: the failure is kept (:attr:`TickLog.failure`), and the
runner's loop makes the safe stop (``log_failed``) at its next check. Every message of a tick
carries the tick's inputs (joints, foot pressure, the frames it used, its deadline), enough
for a replay to re-run it (:mod:`nao_lab.replay.rerun`).
"""

from __future__ import annotations

import logging
from typing import Any

from nao_lab.control.position_controller import ControlOutput
from nao_lab.errors import RecorderError
from nao_lab.estimation.base_estimator import BaseEstimate
from nao_lab.log import schemas
from nao_lab.log.recorder import Recorder
from nao_lab.math.rotations import rpy_from_matrix
from nao_lab.model.output_names import OUTPUT_NAMES
from nao_lab.robot.robot import JointState
from nao_lab.vision.pipeline import VisionResult
from nao_lab.world import WorldState

LOGGER = logging.getLogger(__name__)


class TickLog:
    """The trial's writer of messages (the runner's :attr:`~nao_lab.trial.runner.TrialRunner.log`).

    Args:
        joint_names: The robot's joints, in the order of the targets it is sent.

    Attributes:
        recorder: The trial's log (None: nothing is written).
        foxglove: The live Foxglove view (None: none is served).
        failure: The log's first failure, None while it writes.
    """

    def __init__(self, joint_names: tuple[str, ...]):
        self.recorder: Recorder | None = None
        self.foxglove: Any = None
        self.failure: RecorderError | None = None
        self._joint_names = joint_names

    def record(self, topic: str, stamp_ns: int, message: dict) -> None:
        """One message to the log; a failed log never raises here: the failure is kept, and
        the loop makes the safe stop (``log_failed``) at its next check."""
        if self.foxglove is not None:
            self.foxglove.record(topic, stamp_ns, message)
        if self.recorder is None:
            return
        try:
            self.recorder.record(topic, stamp_ns, message)
        except RecorderError as error:
            self._failed(error)

    def record_image(self, stamp_ns: int, jpeg: bytes) -> None:
        """A camera frame to the log (a failure as in :meth:`record`)."""
        if self.foxglove is not None:
            self.foxglove.record_image_jpeg(stamp_ns, jpeg, "camera")
        if self.recorder is None:
            return
        try:
            self.recorder.record_image_jpeg(stamp_ns, jpeg, "camera")
        except RecorderError as error:
            self._failed(error)

    def _failed(self, error: RecorderError) -> None:
        if self.failure is None:
            self.failure = error
            LOGGER.error("the trial log failed: %s", error)

    def event(self, stamp_ns: int, level: str, message: str, name: str = schemas.TRIAL_EVENT_NAME) -> None:
        LOGGER.info(message)
        self.record(schemas.EVENTS_TOPIC, stamp_ns, schemas.log_event(stamp_ns, level, message, name=name))

    def robot(self, joint_state: JointState, truth: WorldState | None) -> None:
        """The robot's readings and the ground truth, when there is one."""
        self.record("/robot/joint_states", joint_state.stamp_ns, schemas.joint_states(joint_state))
        sensors = schemas.body_sensors(joint_state)
        if sensors is not None:
            self.record(schemas.BODY_SENSORS_TOPIC, joint_state.stamp_ns, sensors)
        if truth is not None:
            # At the reading's instant, with the truth's own stamp inside: a world on another
            # clock (the emulator's) can stamp a tick's truth before the tick's reading, and in
            # log-time order it would then fall among the start's truths, a tick short.
            log_ns = joint_state.stamp_ns
            self.record("/tf", log_ns, schemas.world_transforms(truth))
            self.record("/sim/ground_truth", log_ns, schemas.ground_truth(truth))
            self.record(
                schemas.FOOTPRINTS_TOPIC,
                log_ns,
                schemas.poses_in_frame("world", truth.stamp_ns, [truth.transform_left_sole_to_world, truth.transform_right_sole_to_world]),
            )

    def frame(self, frame: VisionResult, tick: int) -> None:
        recorder = self.recorder
        if recorder is None:
            return
        observations = frame.observations.values()
        detections = [
            schemas.tag_detection(o.tag_id, "tag36h11", o.corners_px.mean(axis=0), o.corners_px, o.decision_margin, o.hamming)
            for o in observations
            if o.corners_px is not None
        ]
        feet = [schemas.foot_on_floor(o.side, o.tag_id, o.x_m, o.y_m, o.yaw_rad) for o in observations if o.detected]
        mode = "tracked" if any(o.search == "roi" for o in observations) else "full_frame"
        self.record("/vision/detections", frame.stamp_ns, schemas.tag_detections(frame.stamp_ns, detections, feet, mode, frame.processing_ms, tick_index=tick))

    def tick(
        self,
        tick: int,
        deadline_ns: int,
        lateness_ns: int,
        joint_state: JointState,
        estimate: BaseEstimate,
        output: ControlOutput,
        truth: WorldState | None,
        overruns: int,
        tick_ms: float,
        frame_to_command_ms: list[float],
    ) -> None:
        """Every message of one tick: with the tick's inputs (joints, foot pressure, the frames
        it used, its deadline), enough for a replay to re-run it."""
        stamp = joint_state.stamp_ns
        yaw = float(rpy_from_matrix(estimate.transform_torso_to_world[:3, :3])[2])
        self.record(
            "/estimate/base",
            stamp,
            schemas.base_estimate(stamp, estimate.position_base_in_world, yaw, estimate.stance, estimate.mode, estimate.vision_age_ns / 1e6),
        )
        self.record("/control/desired", stamp, schemas.control_outputs(stamp, OUTPUT_NAMES, output.h_desired))
        self.record("/control/actual", stamp, schemas.control_outputs(stamp, OUTPUT_NAMES, output.h_actual))
        self.record(
            "/control/error",
            stamp,
            schemas.control_error(
                stamp, OUTPUT_NAMES, output.h_desired - output.h_actual, float(estimate.position_base_in_world[0]), float(output.h_desired[0])
            ),
        )
        self.record(
            "/control/phase",
            stamp,
            schemas.phase(stamp, output.theta_m, output.s, output.stance, output.step_index, "state" if output.theta_source == "feedback" else "time"),
        )
        clamped = [name in output.clamped for name in self._joint_names]
        self.record("/robot/joint_targets", stamp, schemas.joint_targets(stamp, self._joint_names, output.joint_targets_rad, clamped))
        self.record(
            "/control/status",
            deadline_ns,
            schemas.control_status(
                deadline_ns, tick, output.ik_iterations, output.ik_residual, output.ik_converged, lateness_ns / 1e6, tick_ms, overruns, frame_to_command_ms
            ),
        )
        self.robot(joint_state, truth)
        if truth is None:
            torso = estimate.transform_torso_to_world
            self.record(
                "/tf",
                stamp,
                schemas.frame_transforms(
                    [
                        schemas.frame_transform("world", "torso", stamp, torso),
                        schemas.frame_transform("world", f"{estimate.stance}_sole", stamp, estimate.transform_stance_sole_to_world),
                    ]
                ),
            )
            # the stance sole where the controller holds it (at a landing: the new one, as scored)
            self.record(schemas.FOOTPRINTS_TOPIC, stamp, schemas.poses_in_frame("world", stamp, [output.transform_stance_sole_to_world]))
