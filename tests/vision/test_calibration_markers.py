"""A calibration carries its markers: a lab's own layout reaches the checklist, the log and a
replay through the calibration made from it; another layout and a foot tag with a marker's ID
are refused."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import pytest
import yaml

from nao_lab.errors import CalibrationError
from nao_lab.log.reader import read_log
from nao_lab.trial.checklist import ChecklistContext, visibility_items
from nao_lab.vision.calibration import DEFAULT_MAX_RMS_MM, calibration_from_dict, calibration_layout, default_calibration, load_calibration
from nao_lab.vision.feet import FeetConfig, default_feet
from nao_lab.vision.layout import DEFAULT_LAYOUT_RESOURCE, default_layout, load_layout
from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
from nao_lab.vision.synthetic_camera import SyntheticCamera
from tests.vision.conftest import LEFT_SOLE, RIGHT_SOLE
from tests.vision.test_cli_vision import INTRINSICS, _refused, _run

ROOT = Path(__file__).resolve().parents[2]
SHIPPED_LAYOUT = ROOT / "configs" / DEFAULT_LAYOUT_RESOURCE
#: A lab's own floor markers: other IDs, sizes and places than the shipped ones.
LAB_LAYOUT = """\
family: tag36h11
markers:
  - {id: 3, size_m: 0.09, center_m: [-0.10, -0.35], yaw_rad: 0.3}
  - {id: 7, size_m: 0.09, center_m: [0.50, -0.45], yaw_rad: -0.2}
  - {id: 12, size_m: 0.09, center_m: [1.20, -0.38], yaw_rad: 0.0}
  - {id: 21, size_m: 0.09, center_m: [-0.15, 0.42], yaw_rad: 0.5}
  - {id: 25, size_m: 0.09, center_m: [0.55, 0.36], yaw_rad: 0.0}
  - {id: 30, size_m: 0.09, center_m: [1.25, 0.45], yaw_rad: -0.4}
"""
LAB_MARKERS = (3, 7, 12, 21, 25, 30)


def _still_image(path: Path, layout, feet: FeetConfig | None = None) -> Path:
    """The default synthetic camera's view of ``layout``, the robot's feet on the path."""
    world = StaticWorld(world_state_from_soles(LEFT_SOLE, RIGHT_SOLE, stamp_ns=1))
    cv2.imwrite(str(path), SyntheticCamera(world, layout=layout, feet=feet, seed=7).render_frame(0).image)
    return path


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A lab's layout, its calibration by `nao-lab calibrate`, a config naming only that
    calibration, and a short trial's log under it."""
    from nao_lab.cli import main

    folder = tmp_path_factory.mktemp("lab")
    (folder / "layout.yaml").write_text(LAB_LAYOUT)
    layout = load_layout(folder / "layout.yaml")
    image = _still_image(folder / "floor.png", layout)
    calibration = folder / "cal.yaml"
    assert (
        main(["calibrate", "--image", str(image), "--layout", str(folder / "layout.yaml"), "--intrinsics", str(INTRINSICS), "--output", str(calibration)]) == 0
    )
    config = folder / "lab.yaml"
    config.write_text("name: lab\nvision:\n  calibration: cal.yaml\n")
    return {"folder": folder, "layout": layout, "calibration": calibration, "config": config}


@pytest.fixture(scope="module")
def lab_trial(lab: dict) -> dict:
    """A 1 s simulated trial under the lab's calibration: its stderr and its log."""
    import contextlib
    import io

    from nao_lab.cli import main

    out, err = io.StringIO(), io.StringIO()
    argv = ["run-trial", "--fast", "--duration", "1", "--config", str(lab["config"]), "--output", str(lab["folder"] / "trials"), "--json", "--no-dashboard"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    assert code == 0, err.getvalue()
    return {"err": err.getvalue(), "log": Path(json.loads(out.getvalue())["log_path"])}


def _without_layout(lab: dict, name: str) -> Path:
    """The lab's calibration as files from before calibrations carried their layout: ids and a hash."""
    data = yaml.safe_load(lab["calibration"].read_text())
    del data["layout"]
    path = lab["folder"] / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_calibration_carries_the_layout_it_was_made_from(lab: dict) -> None:
    calibration = load_calibration(lab["calibration"])
    assert calibration.markers_used == LAB_MARKERS
    assert calibration.layout is not None and calibration.layout.sha256() == lab["layout"].sha256() == calibration.layout_sha256
    assert calibration_layout(calibration, str(lab["calibration"])) == calibration.layout
    edited = yaml.safe_load(lab["calibration"].read_text())
    edited["layout"]["markers"][0]["center_m"] = [0.0, -0.35]
    with pytest.raises(CalibrationError, match="its layout does not match its layout_sha256"):
        calibration_from_dict(edited, "cal.yaml")


def test_the_checklist_looks_for_the_calibrations_markers_only(lab_trial: dict) -> None:
    lines = lab_trial["err"].splitlines()
    markers = next(line for line in lines if "] markers:" in line)
    assert markers.strip() == "[ok] markers: 6 of 6 visible"
    assert "nao-lab run-trial: pre-trial checklist (all ok):" in lines


def test_the_log_attaches_the_calibrations_layout(lab: dict, lab_trial: dict) -> None:
    log = read_log(lab_trial["log"], topics=())
    attached = next(a for a in log.attachments if a.name == "layout.yaml")
    assert yaml.safe_load(attached.data) == lab["layout"].to_dict()
    assert log.metadata["calibration"]["layout"] == f"the layout in {lab['calibration']}"


def test_replay_through_the_calibration_uses_its_layout(lab: dict, lab_trial: dict, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(["replay", str(lab_trial["log"]), "--calibration", str(lab["calibration"]), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["layout_sha256"] == lab["layout"].sha256() and report["same_layout_as_trial"] is True
    assert report["p_b_shift_max_abs_m"] == {"x": 0.0, "y": 0.0}  # the trial's own calibration
    # a calibration that does not carry its layout finds the trial's logged one by its hash
    code, out, err = _run(["replay", str(lab_trial["log"]), "--calibration", str(_without_layout(lab, "bare.yaml"))], capsys)
    assert code == 0, err
    assert "layout.yaml (the trial's layout)" in out


def test_a_layout_other_than_the_calibrations_is_refused_naming_both_hashes(lab: dict, lab_trial: dict, capsys: pytest.CaptureFixture[str]) -> None:
    shipped, lab_hash = default_layout().sha256(), lab["layout"].sha256()
    config, calibration = str(lab["config"]), str(lab["calibration"])
    for argv in (
        ["run-trial", "--fast", "--duration", "1", "--config", config, "--layout", str(SHIPPED_LAYOUT), "--no-dashboard", "--output", str(lab["folder"])],
        ["replay", str(lab_trial["log"]), "--calibration", calibration, "--layout", str(SHIPPED_LAYOUT)],
    ):
        code, _, err = _run(argv, capsys)
        assert code == 2 and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
        assert shipped in err and lab_hash in err and str(SHIPPED_LAYOUT) in err and calibration in err
    # ids and a hash only, and not the shipped layout's: the layout must be given
    bare = _without_layout(lab, "bare_run.yaml")
    _refused(
        ["run-trial", "--fast", "--duration", "1", "--calibration", str(bare), "--no-dashboard", "--output", str(lab["folder"])],
        capsys,
        f"(layout_sha256 {lab_hash}) that it does not carry",
    )


def test_the_shipped_layout_is_taken_only_for_a_calibration_made_from_it(lab: dict) -> None:
    assert calibration_layout(default_calibration(), "shipped") == default_layout()
    bare = load_calibration(_without_layout(lab, "bare_api.yaml"))
    assert calibration_layout(bare, "bare.yaml", lab["layout"]) == lab["layout"]
    with pytest.raises(CalibrationError, match="give that layout with --layout FILE"):
        calibration_layout(bare, "bare.yaml")


def test_a_foot_tag_with_a_floor_markers_id_is_refused(lab: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    feet = default_feet().to_dict()
    feet["feet"]["left"]["id"] = 12
    (tmp_path / "feet.yaml").write_text(yaml.safe_dump(feet))
    config = tmp_path / "lab.yaml"
    config.write_text(f"name: lab\nvision:\n  calibration: {lab['calibration']}\n  feet: feet.yaml\n")
    _refused(
        ["run-trial", "--fast", "--duration", "1", "--config", str(config), "--no-dashboard", "--output", str(tmp_path)],
        capsys,
        "the left foot's tag ID 12 is also a floor marker",
    )
    # the checklist, given such feet, does not call them ok
    context = ChecklistContext(load_calibration(lab["calibration"]), "cal.yaml", True, LAB_MARKERS, {"left": 12, "right": 11}, DEFAULT_MAX_RMS_MM)
    feet_item = visibility_items(context, [*LAB_MARKERS, 11])[1]
    assert not feet_item.ok and "left (tag 12): a floor marker's ID" in feet_item.detail
    # calibrate: a foot tag in view with a marker's ID
    left = dataclasses.replace(default_feet().left, tag_id=21)
    image = _still_image(tmp_path / "floor.png", lab["layout"], FeetConfig(left, default_feet().right))
    _refused(
        ["calibrate", "--image", str(image), "--layout", str(lab["folder"] / "layout.yaml"), "--output", str(tmp_path / "c.yaml")],
        capsys,
        "marker ID 21 is seen twice in one frame",
    )
