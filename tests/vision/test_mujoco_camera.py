"""--camera mujoco: the overhead webcam rendered by MuJoCo from the physics scene.

The rendering tests run in a fresh interpreter: MuJoCo fixes its OpenGL backend when first
imported, and the suite's other modules import it without one for rendering.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

# the physics NAO at the trial's start, rendered with and without its body; every tag found by
# pupil-apriltags in the rendered frames, against the corners the truth projects
_MEASURE = textwrap.dedent(
    """
    import json
    import cv2
    import numpy as np
    from nao_lab.vision.mujoco_camera import choose_gl_backend
    backend = choose_gl_backend()
    from nao_lab.clock import SimClock
    from nao_lab.config import load_config
    from nao_lab.control.position_controller import start_posture
    from nao_lab.model.mjcf import mjcf_from_params
    from nao_lab.model.nao_model import NaoModel
    from nao_lab.model.params import robot_params
    from nao_lab.trial.physics_robot import physics_robot
    from nao_lab.vision.calibration import default_calibration
    from nao_lab.vision.camera_model import PinholeCamera
    from nao_lab.vision.detector import TagDetector
    from nao_lab.vision.feet import default_feet
    from nao_lab.vision.intrinsics import CameraIntrinsics
    from nao_lab.vision.layout import default_layout
    from nao_lab.vision.mujoco_camera import MujocoCamera
    from nao_lab.vision.synthetic_camera import IDEAL_EFFECTS

    loaded = load_config(None)
    joints, pose = start_posture(NaoModel(robot_params("V6")), loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
    robot = physics_robot(loaded, SimClock(), 0, joints, loaded.gait.stance, pose)
    calibration = default_calibration()
    camera = PinholeCamera(CameraIntrinsics(calibration.camera_matrix, calibration.dist_coeffs, calibration.image_size), calibration.transform_camera_to_world)
    out = {"backend": backend}
    for body in (False, True):
        rendered = MujocoCamera(mjcf_from_params(robot.params, robot.options), robot.params, camera, default_layout(), default_feet(), effects=IDEAL_EFFECTS, show_body=body)
        image, truth = rendered.render(robot.world_state(), 0)
        errors = {}
        for detection in TagDetector().detect(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)):
            feet = {f.tag_id: f.tag_corners_px for f in truth.feet.values()}
            expected = truth.marker_corners_px.get(detection.tag_id, feet.get(detection.tag_id))
            errors[detection.tag_id] = float(np.abs(np.asarray(detection.corners_px) - expected).max())
        out["body" if body else "no_body"] = {
            "errors_px": errors,
            "hidden": {side: rendered.tag_hidden_share(side) for side in ("left", "right")},
            "occluded": {side: truth.feet[side].occluded for side in ("left", "right")},
            "markers": sorted(truth.marker_corners_px),
            "shape": list(image.shape),
        }
        rendered.close()

    # a knock of the camera (at 0 s): the markers are found where the moved camera projects them
    import dataclasses
    from nao_lab.vision import webcam_effects
    from nao_lab.vision.synthetic_camera import SyntheticEffects
    knock = webcam_effects.PoseChange(at_s=0.0, translation_mm=(5.0, 0.0, 0.0), rotation_mrad=(0.0, 0.0, 2.0))
    knocked = MujocoCamera(mjcf_from_params(robot.params, robot.options), robot.params, camera, default_layout(), default_feet(), effects=dataclasses.replace(IDEAL_EFFECTS, webcam=webcam_effects.WebcamEffects(pose=knock)), show_body=False)
    image, _ = knocked.render(robot.world_state(), 1)
    moved, nominal = [], []
    for detection in TagDetector().detect(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)):
        if detection.tag_id in knocked.layout.tag_ids:
            corners = knocked.layout.marker(detection.tag_id).corners_in_world()
            moved.append(float(np.abs(np.asarray(detection.corners_px) - knocked.camera.project(corners)).max()))
            nominal.append(float(np.abs(np.asarray(detection.corners_px) - camera.project(corners)).max()))
    out["knock"] = {"moved_px": max(moved), "nominal_px": min(nominal), "markers": len(moved)}
    knocked.close()

    # motion blur with the robot moving at 0.3 m/s: the feet smear, the still floor does not
    qvel = np.zeros(robot.mj_model.nv)
    qvel[0] = 0.3
    frames = {}
    for name, webcam in (("sharp", webcam_effects.NO_WEBCAM_EFFECTS), ("blurred", webcam_effects.WebcamEffects(motion_blur=webcam_effects.MotionBlur(exposure_s=1 / 30)))):
        moving = MujocoCamera(mjcf_from_params(robot.params, robot.options), robot.params, camera, default_layout(), default_feet(), effects=dataclasses.replace(IDEAL_EFFECTS, webcam=webcam), show_body=False)
        still = robot.world_state()
        frames[name], truth = moving.render(dataclasses.replace(still, physics=(still.physics[0], qvel)), 0)
        moving.close()
    difference = np.abs(frames["sharp"].astype(np.int16) - frames["blurred"].astype(np.int16)).max(axis=2)
    feet = np.vstack([f.tag_corners_px for f in truth.feet.values()])
    x0, y0 = feet.min(axis=0).astype(int) - 20
    x1, y1 = feet.max(axis=0).astype(int) + 20
    marker = truth.marker_corners_px[1]
    mx0, my0 = marker.min(axis=0).astype(int) - 5
    mx1, my1 = marker.max(axis=0).astype(int) + 5
    out["motion_blur"] = {"feet_max_dn": int(difference[y0:y1, x0:x1].max()), "marker_max_dn": int(difference[my0:my1, mx0:mx1].max())}
    print(json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def rendered():
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    result = subprocess.run([sys.executable, "-c", _MEASURE], capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_every_tag_is_found_at_the_corners_the_truth_projects(rendered):
    """The render's pose, intrinsics and distortion are the calibration's, the tags the physics'."""
    frame = rendered["no_body"]
    assert frame["shape"] == [1080, 1920, 3]
    assert set(frame["errors_px"]) == {str(i) for i in frame["markers"]} | {"10", "11"}
    assert max(frame["errors_px"].values()) < 1.0, frame["errors_px"]
    assert frame["hidden"] == {"left": 0.0, "right": 0.0} and not any(frame["occluded"].values())


@pytest.mark.slow
def test_the_robots_legs_hide_a_foot_tag_at_the_start(rendered):
    """At the path's start the camera looks at the feet past the knees: the same pose with the
    body drawn hides the right foot's tag, and pupil-apriltags no longer finds it."""
    frame = rendered["body"]
    assert frame["hidden"]["right"] > 0.5 and frame["occluded"]["right"]
    assert "11" not in frame["errors_px"] and "11" in rendered["no_body"]["errors_px"]
    # the floor markers clear of the robot are still found where they were
    assert {"0", "1", "2"} <= set(frame["errors_px"]) and max(frame["errors_px"].values()) < 1.0


@pytest.mark.slow
def test_a_knocked_camera_shows_the_markers_where_the_moved_camera_projects_them(rendered):
    """camera.effects.pose moves MuJoCo's camera, not the calibration: the 5 mm / 2 mrad knock
    moves the markers in the image by pixels, and they sit where the moved camera puts them."""
    knock = rendered["knock"]
    assert knock["markers"] >= 6 and knock["moved_px"] < 1.0 and knock["nominal_px"] > 2.0, knock


@pytest.mark.slow
def test_motion_blur_smears_the_moving_feet_and_leaves_the_floor(rendered):
    """Renders over a 1/30 s exposure with the robot moving at 0.3 m/s (9 mm, ~9 px)."""
    blur = rendered["motion_blur"]
    assert blur["feet_max_dn"] > 60 and blur["marker_max_dn"] <= 2, blur


def _run_trial(tmp_path, *extra: str, env: dict | None = None) -> subprocess.CompletedProcess:
    argv = ["run-trial", "--robot", "mujoco", "--camera", "mujoco", "--json", "--no-dashboard", "--output", str(tmp_path), *extra]
    return subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=600, env=env)


def test_a_machine_without_headless_opengl_is_told_in_one_line(tmp_path):
    """OSMesa is a backend MuJoCo knows that this machine lacks (where it has it, this renders)."""
    result = _run_trial(tmp_path, "--fast", "--duration", "0.1", env=dict(os.environ, MUJOCO_GL="osmesa"))
    if result.returncode == 0:
        pytest.skip("this machine has OSMesa")
    assert result.returncode == 2 and result.stdout == "", result.stderr
    assert result.stderr.count("\n") == 1 and "cannot render headless" in result.stderr and "MUJOCO_GL=osmesa" in result.stderr
    assert not list(tmp_path.glob("*.mcap"))  # refused before anything started


@pytest.mark.parametrize(
    ("extra", "says"),
    # (refusing real time measures the machine's render rate first, seconds: .ci/run runs it after the default suite)
    [(("--fast",), "--robot mujoco"), pytest.param(("--robot", "mujoco"), "--fast", marks=pytest.mark.slow)],
    ids=["kinematic robot", "real time"],
)
def test_the_rendered_camera_refuses_what_it_cannot_do_in_one_line(tmp_path, extra, says):
    argv = ["run-trial", "--camera", "mujoco", "--json", "--no-dashboard", "--output", str(tmp_path), *extra]
    result = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and says in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_a_calibration_without_a_pose_is_refused_in_one_line(tmp_path):
    """A homography maps the floor only: there is no camera pose to render from."""
    homography = tmp_path / "homography.yaml"
    made = subprocess.run(
        [sys.executable, "-m", "nao_lab.cli", "calibrate", "--camera", "synthetic", "--homography-only", "--output", str(homography)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert made.returncode == 0, made.stderr
    result = _run_trial(tmp_path, "--fast", "--calibration", str(homography))
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "homography only" in result.stderr and "Traceback" not in result.stderr, result.stderr


@pytest.mark.slow
def test_a_closed_loop_trial_on_the_rendered_camera_and_body(tmp_path):
    """The shipped rendered lab (the overhead camera, the tags on plates ahead of the toes), 6 s
    with noise on: the body hides no stance tag for long, every rendered frame is processed, the
    log says what the camera was, and replay --calibration and --rerun read it."""
    config = tmp_path / "noisy.yaml"
    config.write_text("camera:\n  effects: {noise: true}\n")
    result = _run_trial(tmp_path, "--fast", "--duration", "6", "--config", str(config))
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    assert metrics["abort_reason"] is None and metrics["frames_processed"] == metrics["frames_captured"] >= 170
    assert metrics["lost_ticks"] <= 0.01 * metrics["ticks"] and metrics["rms_estimate_error_m"] < 0.002, metrics
    assert metrics["stop_confirmed"] and "both soles down" in metrics["stop_summary"], metrics["stop_summary"]
    from nao_lab.log.reader import read_head_metadata

    metadata = read_head_metadata(metrics["log_path"])
    assert metadata["calibration"]["resource"] == "calibration/rendered_overhead.yaml"
    camera = metadata["camera"]
    assert camera["source"] == "mujoco" and camera["gl_backend"] in ("egl", "osmesa") and camera["resolution"] == "1920x1080"
    assert camera["mujoco"].startswith(("3.", "4.")) and "castshadow" in camera["lights"] and "noise_sigma" in camera["effects"]
    assert camera["body"].startswith("drawn")
    replay = subprocess.run(
        [
            sys.executable,
            "-m",
            "nao_lab.cli",
            "replay",
            metrics["log_path"],
            "--calibration",
            str(CONFIGS / "calibration" / "rendered_overhead.yaml"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert replay.returncode == 0, replay.stderr
    recalibrated = json.loads(replay.stdout)
    # the same calibration the trial ran with: the soles recomputed from the logged corners move nothing
    assert recalibrated["same_layout_as_trial"] and recalibrated["ticks"] >= 290 and recalibrated["p_b_shift_max_abs_m"] == {"x": 0.0, "y": 0.0}
    rerun = subprocess.run(
        [sys.executable, "-m", "nao_lab.cli", "replay", metrics["log_path"], "--rerun", "--json"], capture_output=True, text=True, timeout=300
    )
    assert rerun.returncode == 0, rerun.stderr
    report = json.loads(rerun.stdout)
    assert report["ticks"] >= 290 and not report["diverged"] and report["first_divergence"] is None


#: A trial on the synthetic camera's calibration and feet with the body drawn, run as run-trial runs it (in a
#: process of its own: MuJoCo takes its OpenGL backend at its first import), then the physics'
#: truth of the soles after the stop.
_HIDDEN_TAGS_TRIAL = textwrap.dedent(
    """
    import json, math, os, sys
    os.environ.setdefault("MUJOCO_GL", "egl")
    from nao_lab.config import load_config
    from nao_lab.log.recorder import Recorder
    from nao_lab.trial.factory import build_trial

    parts = build_trial(load_config(sys.argv[2]), robot_name="mujoco", camera_source="mujoco", duration_s=6.0, realtime=False)
    with parts.robot, parts.vision:
        with Recorder(sys.argv[1], metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            parts.runner.start_up()
            result = parts.runner.run()
    world = parts.robot.world_state()
    soles = {side: world.transform_sole_to_world(side) for side in ("left", "right")}
    print(json.dumps({
        "abort": None if result.abort is None else [result.abort.reason, result.abort.message],
        "standing": result.stop.standing,
        "sole_height_mm": {side: 1e3 * float(sole[2, 3]) for side, sole in soles.items()},
        "sole_tilt_deg": {side: math.degrees(math.acos(min(1.0, float(sole[2, 2])))) for side, sole in soles.items()},
    }))
    """
)


@pytest.mark.slow
def test_where_the_rendered_legs_hide_the_tags_the_trial_stops_standing_and_says_why(tmp_path):
    """The synthetic camera's oblique pose and tags on top of the feet, with the body drawn: the
    crouched walk's knees and thighs lie over the tags, the stance tag goes unseen past the
    timeout, and the trial stops on both feet (by the physics' truth) with a message that names
    the body, not the lighting."""
    from nao_lab.trial.safety import RENDERED_BODY_VIEW_HINT

    config = tmp_path / "top_of_the_feet.yaml"
    config.write_text(f"vision:\n  feet: {CONFIGS / 'feet.yaml'}\n  calibration: {CONFIGS / 'calibration' / 'default_synthetic.yaml'}\n")
    argv = [sys.executable, "-c", _HIDDEN_TAGS_TRIAL, str(tmp_path / "trial.mcap"), str(config)]
    result = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    reason, message = outcome["abort"]
    assert reason == "tags_lost" and message.endswith(RENDERED_BODY_VIEW_HINT), message
    assert outcome["standing"]
    for side in ("left", "right"):
        assert abs(outcome["sole_height_mm"][side]) < 3.0 and outcome["sole_tilt_deg"][side] < 2.0, outcome


@pytest.mark.slow
def test_the_closed_loop_sees_the_rendered_feet_without_the_body(tmp_path):
    """camera.rendered_body: false, blur and noise on: the trial's tracker finds the rendered foot
    tags in every frame, and p_b follows the physics' truth (with the body the tags are hidden)."""
    config = tmp_path / "rendered_feet.yaml"
    config.write_text("camera:\n  rendered_body: false\n  effects: {noise: true, mjpeg: true}\n")
    result = _run_trial(tmp_path, "--fast", "--duration", "2.5", "--config", str(config))
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    assert metrics["abort_reason"] is None and metrics["frames_processed"] == metrics["frames_captured"] >= 70
    assert metrics["lost_ticks"] <= 0.01 * metrics["ticks"] and metrics["rms_estimate_error_m"] < 0.002
    from nao_lab.log.reader import read_head_metadata

    assert read_head_metadata(metrics["log_path"])["camera"]["body"].startswith("hidden")


def _stamp_ns(message: dict) -> int:
    return message["timestamp"]["sec"] * 1_000_000_000 + message["timestamp"]["nsec"]


@pytest.mark.slow
def test_track_on_a_rendered_recording_recovers_the_true_stance_soles(tmp_path):
    """`track` reads the rendered frames back from `--save-video`; its soles on the floor against
    the physics' (the log's /sim/ground_truth at each frame's capture instant)."""
    import csv

    import numpy as np

    from nao_lab.log.reader import iter_log
    from nao_lab.log.schemas import transform_from_pose

    config = tmp_path / "rendered_feet.yaml"
    config.write_text("camera:\n  rendered_body: false\n  effects: {noise: true}\n")
    video, tracks = tmp_path / "rendered.mp4", tmp_path / "tracks.csv"
    result = _run_trial(tmp_path, "--fast", "--duration", "2.5", "--config", str(config), "--save-video", str(video))
    assert result.returncode == 0, result.stderr
    log_path = json.loads(result.stdout)["log_path"]
    argv = ["track", str(video), "--calibration", "configs/calibration/default_synthetic.yaml", "--output", str(tracks), "--json"]
    tracked = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=300)
    assert tracked.returncode == 0, tracked.stderr
    captures, truth_ns, truth = [], [], {"left": [], "right": []}
    for entry in iter_log(log_path, topics=["/vision/detections", "/sim/ground_truth"]):
        if entry.topic == "/vision/detections":
            captures.append(_stamp_ns(entry.message))
            continue
        truth_ns.append(_stamp_ns(entry.message))
        for side in truth:
            sole = transform_from_pose(entry.message[f"{side}_sole"])
            truth[side].append((sole[0, 3], sole[1, 3], math.atan2(sole[1, 0], sole[0, 0]), sole[2, 3]))
    truth_ns, truth = np.array(truth_ns, dtype=np.float64), {side: np.array(rows) for side, rows in truth.items()}
    errors = []
    with tracks.open() as stream:
        for row in csv.DictReader(stream):
            capture = int(row["frame"]) - 1  # the video's first frame is the one taken before the first tick
            if row["detected"] != "1" or not 0 <= capture < len(captures) or not truth_ns[0] <= captures[capture] <= truth_ns[-1]:
                continue
            x, y, yaw, z = (np.interp(captures[capture], truth_ns, truth[row["foot"]][:, k]) for k in range(4))
            if z < 0.0005:  # a sole on the floor: the planar tracker's case
                errors.append((float(row["x_m"]) - x, float(row["y_m"]) - y, math.remainder(float(row["yaw_rad"]) - yaw, math.tau)))
    errors = np.array(errors)
    assert len(errors) >= 80  # both feet on the floor at the start, one through each stance after
    assert np.sqrt(np.mean(errors[:, 0] ** 2 + errors[:, 1] ** 2)) < 0.001 and np.degrees(np.sqrt(np.mean(errors[:, 2] ** 2))) < 0.5
