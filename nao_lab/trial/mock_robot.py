"""The kinematic mock, wired to an experiment: its start posture and its stand.

The mock (:mod:`nao_lab.robot.kinematic_mock`) imports nothing from the controller; this
module, on the wiring side, gives it what comes from the controller's kinematics: the start
posture of a trial (or the StandInit a NAO wakes up in, where a trial would put it) and the
stand planner of its ``stand()``.
"""

from __future__ import annotations

import numpy as np

from nao_lab.clock import Clock
from nao_lab.config import LoadedConfig
from nao_lab.control.ik import StanceIK
from nao_lab.control.position_controller import start_posture
from nao_lab.math.rotations import planar_transform
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import OUTPUT_NAMES
from nao_lab.model.params import robot_params
from nao_lab.model.postures import stand_init_joints
from nao_lab.robot.kinematic_mock import KinematicMockRobot, StandPosture

_OUTPUT = {name: i for i, name in enumerate(OUTPUT_NAMES)}


def double_support_stand(model: NaoModel) -> StandPosture:
    """The stand posture of the body ``model`` describes (a :data:`StandPlanner`).

    The returned function puts the swing sole straight down onto the floor, flat, where it
    is, and the torso, upright and at its height, over the middle of the two feet, by the
    stance IK on ``model``. Where that posture is out of reach it returns StandInit, as
    NAO's own posture manager would go to it: the feet then come together, both on the floor.
    """
    ik = StanceIK(model, tolerance=1e-6, max_iterations=50)

    def stand(stance: str, transform_stance_sole_to_world: np.ndarray, joints_rad: np.ndarray) -> np.ndarray | None:
        q = model.configuration_from_stance(stance, transform_stance_sole_to_world, joints_rad)
        h = ik.outputs.values(q, stance)
        stance_x, stance_y = transform_stance_sole_to_world[0, 3], transform_stance_sole_to_world[1, 3]
        swing_x, swing_y = stance_x + h[_OUTPUT["x_sw"]], h[_OUTPUT["y_sw"]]
        h[_OUTPUT["z_sw"]] = h[_OUTPUT["roll_sw"]] = h[_OUTPUT["pitch_sw"]] = 0.0
        h[_OUTPUT["x_b"]], h[_OUTPUT["y_b"]] = 0.5 * (stance_x + swing_x), 0.5 * (stance_y + swing_y)
        h[_OUTPUT["roll_b"]] = h[_OUTPUT["pitch_b"]] = 0.0
        result = ik.solve(h, stance, transform_stance_sole_to_world, joints_rad)
        return result.joint_positions_rad if result.converged else stand_init_joints()

    return stand


def kinematic_mock_at_start(loaded: LoadedConfig, clock: Clock, seed: int | None = None) -> KinematicMockRobot:
    """The kinematic mock in the start posture of a config's trial, on ``clock``.

    The stance sole stands where x_b(0) = x_d(0) + the initial error puts it and the joints
    are commanded to the start posture, both by the nominal model (see
    :func:`nao_lab.control.position_controller.start_posture`), as a trial would set a real
    NAO up; the mock's body, servos and seeded disturbances come from the config's ``mock``
    section.

    Args:
        loaded: The experiment config.
        clock: The run's clock.
        seed: Seed of the mock's body and disturbances; the config's trial seed when None.
    """
    cfg = loaded.config
    joints_rad, transform_stance_sole_to_world = start_posture(
        NaoModel(robot_params(cfg.robot.version)), loaded.gait, loaded.xd, cfg.initial_error_m, loaded.gait.stance
    )
    return _configured_mock(loaded, clock, seed, joints_rad, transform_stance_sole_to_world, double_support=False)


def kinematic_mock_in_stand_init(loaded: LoadedConfig, clock: Clock, seed: int | None = None) -> KinematicMockRobot:
    """The kinematic mock standing in StandInit where a config's trial would start, on ``clock``.

    This is how a NAO waits for a trial: awake or not, in StandInit, both soles flat on the
    floor, feet together under the hips. The trial's stance sole (``loaded.gait.stance``)
    stands where the trial puts it in x (that of
    :func:`nao_lab.control.position_controller.start_posture`) and at StandInit's hip width
    in y; the other foot stands beside it. The mock's legs differ from each other by its
    link scaling: it leans on the other sole until that one touches the floor too (see
    ``double_support`` of :class:`KinematicMockRobot`). Body, servos and seeded disturbances
    come from the config's ``mock`` section, as in :func:`kinematic_mock_at_start`.

    Args:
        loaded: The experiment config.
        clock: The run's clock.
        seed: Seed of the mock's body and disturbances; the config's trial seed when None.
    """
    joints_rad, transform_stance_sole_to_world = stand_init_placement(loaded)
    return _configured_mock(loaded, clock, seed, joints_rad, transform_stance_sole_to_world, double_support=True)


def stand_init_placement(loaded: LoadedConfig) -> tuple[np.ndarray, np.ndarray]:
    """StandInit's joints, and where its stance sole stands for a config's trial: at the
    trial's start x, at StandInit's hip width in y (any simulated robot waiting for a trial)."""
    params = robot_params(loaded.config.robot.version)
    model = NaoModel(params)
    stance = loaded.gait.stance
    _, transform_start_sole_to_world = start_posture(model, loaded.gait, loaded.xd, loaded.config.initial_error_m, stance)
    joints_rad = stand_init_joints()
    hip_y_m = float(model.transform_sole_to_torso(stance, joints_rad)[1, 3])
    return joints_rad, planar_transform(float(transform_start_sole_to_world[0, 3]), hip_y_m, 0.0)


def _configured_mock(
    loaded: LoadedConfig, clock: Clock, seed: int | None, joints_rad: np.ndarray, transform_stance_sole_to_world: np.ndarray, double_support: bool
) -> KinematicMockRobot:
    """The mock of a config's ``mock`` section and robot version, with its stand planner."""
    cfg = loaded.config
    return KinematicMockRobot(
        robot_params(cfg.robot.version),
        clock,
        joints_rad,
        loaded.gait.stance,
        transform_stance_sole_to_world,
        disturbances=loaded.mock_disturbances(cfg.trial.seed if seed is None else seed),
        stand_planner=double_support_stand,
        double_support=double_support,
    )
