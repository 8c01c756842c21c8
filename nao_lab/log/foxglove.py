"""The Foxglove / Lichtblick layout shipped with nao-lab, which lays out a trial log's panels.

Import it once (Layouts > Import from file) and open a trial's MCAP file: the camera image, the
torso and soles in 3D with their footprints, x_b against x_d(t), the tracking error x_b - x_d,
y_b, the gait phase s, and the trial events. Its message paths name the fields of
:mod:`nao_lab.log.schemas`; tests/log/test_foxglove_layout.py checks them against a real log.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: The layout's file name inside the package.
FOXGLOVE_LAYOUT_NAME = "foxglove_layout.json"


def foxglove_layout_path() -> Path:
    """The shipped layout JSON, as installed with the package."""
    return Path(str(resources.files("nao_lab.log").joinpath(FOXGLOVE_LAYOUT_NAME)))
