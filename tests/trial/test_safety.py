"""The safety envelope: every limit aborts with its reason; the open loop may drift."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from nao_lab.config import load_config
from nao_lab.control.ik import bent_knee_joints
from nao_lab.math.rotations import matrix_from_rpy
from nao_lab.model.nao_model import NaoModel
from nao_lab.trial.factory import build_trial
from nao_lab.trial.safety import SafetyEnvelope, SafetyLimits


@pytest.fixture(scope="module")
def envelope():
    model = NaoModel()
    return SafetyEnvelope(SafetyLimits(), model.joint_names, model.lower_rad, model.upper_rad), bent_knee_joints(model), model


def _torso(height=0.31, roll=0.0):
    transform = np.eye(4)
    transform[:3, :3] = matrix_from_rpy(roll, 0.0, 0.0)
    transform[2, 3] = height
    return transform


def test_a_good_tick_passes(envelope):
    safety, joints, _ = envelope
    assert safety.check(1, 0.002, 0.05, False, joints, _torso()) is None


@pytest.mark.parametrize("kwargs, reason", [
    ({"x_error_m": 0.2}, "tracking_error"),
    ({"x_error_m": math.nan}, "tracking_error"),
    ({"vision_age_s": 5.0}, "tags_lost"),
    ({"torso": _torso(height=0.1)}, "fallen"),
    ({"torso": _torso(roll=math.radians(45))}, "fallen"),
])  # fmt: skip
def test_each_limit_aborts_with_its_reason(envelope, kwargs, reason):
    safety, joints, _ = envelope
    args = {"x_error_m": 0.0, "vision_age_s": 0.0, "torso": _torso()} | kwargs
    abort = safety.check(7, args["x_error_m"], args["vision_age_s"], False, joints, args["torso"])
    assert abort is not None and abort.reason == reason and abort.stamp_ns == 7 and abort.message


def test_a_joint_at_its_limit_is_named(envelope):
    safety, joints, model = envelope
    at_limit = joints.copy()
    at_limit[model.joint_names.index("LKneePitch")] = model.upper_rad[model.joint_names.index("LKneePitch")]
    abort = safety.check(1, 0.0, 0.0, False, at_limit, _torso())
    assert abort.reason == "joint_limit" and "LKneePitch" in abort.message


def test_repeated_ik_failures_abort_but_isolated_ones_do_not():
    model = NaoModel()
    safety = SafetyEnvelope(SafetyLimits(max_consecutive_ik_failures=3), model.joint_names, model.lower_rad, model.upper_rad)
    joints = bent_knee_joints(model)
    for ik_failed in (True, True, False, True, True):
        assert safety.check(1, 0.0, 0.0, ik_failed, joints, _torso()) is None
    assert safety.check(1, 0.0, 0.0, True, joints, _torso()).reason == "ik_failures"


def _config_with_tight_bound(tmp_path):
    raw = yaml.safe_load(Path("configs/default.yaml").read_text())
    raw["gait"] = str(Path("configs/gaits/default.yaml").resolve())
    raw["trial"]["max_abs_x_error_m"] = 0.004
    path = tmp_path / "tight.yaml"
    path.write_text(yaml.safe_dump(raw))
    return load_config(path)


def test_the_tracking_bound_stops_a_closed_loop_but_not_the_open_loop_baseline(tmp_path):
    loaded = _config_with_tight_bound(tmp_path)
    closed = build_trial(loaded, duration_s=3.0, realtime=False)  # the 1 cm initial error exceeds 4 mm
    with closed.robot, closed.vision:
        assert closed.runner.run().abort.reason == "tracking_error"
    baseline = build_trial(loaded, duration_s=3.0, realtime=False, open_loop=True)
    with baseline.robot, baseline.vision:
        assert baseline.runner.run().abort is None
