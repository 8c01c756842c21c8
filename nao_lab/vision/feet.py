"""Foot tags: which tag36h11 tag sits where on each of NAO's feet.

File format (YAML)::

    feet:   # tag centre in the sole frame (x forward, y left) [m]; tag height above the floor [m];
            # yaw_rad: from the sole's x axis to the tag's x axis
      left:  {id: 10, size_m: 0.06, offset_m: [0.02, 0.0], height_m: 0.045, yaw_rad: 0.0}
      right: {id: 11, size_m: 0.06, offset_m: [0.02, 0.0], height_m: 0.045, yaw_rad: 0.0}

The sole frame is NAOqi's (x forward, y left, z up), its origin on the floor under the ankle
when the foot is flat. The tag lies flat (its normal along the sole's z).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import ConfigError
from nao_lab.vision.layout import MarkerLayout, _finite, parse_tag_id_and_size
from nao_lab.vision.resources import read_config_text
from nao_lab.yaml_io import read_yaml

#: Shipped default foot-tag mounting.
DEFAULT_FEET_RESOURCE = "feet.yaml"
#: The shipped foot tags where a camera sees them past a crouched NAO's legs and hands: on
#: plates ahead of the toes (what a rendered robot body is drawn with; see the file).
TOE_PLATE_FEET_RESOURCE = "feet_toe_plates.yaml"
#: The two feet, in this order everywhere.
SIDES: tuple[str, str] = ("left", "right")


@dataclass(frozen=True)
class FootTag:
    """The tag on one foot and how it is mounted.

    Attributes:
        side: "left" or "right".
        tag_id: tag36h11 ID.
        size_m: Edge of the black square [m].
        offset_m: (x, y) of the tag centre in the sole frame [m].
        height_m: Height of the tag surface above the sole plane [m].
        yaw_rad: Angle from the sole's x axis to the tag's x axis [rad].
    """

    side: str
    tag_id: int
    size_m: float
    offset_m: tuple[float, float]
    height_m: float
    yaw_rad: float = 0.0

    @functools.cached_property
    def transform_tag_to_sole(self) -> np.ndarray:
        """4x4 pose of the tag frame in the sole frame (computed once: every frame uses it; read-only)."""
        cos_yaw, sin_yaw = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        transform = np.eye(4)
        transform[:2, :2] = [[cos_yaw, -sin_yaw], [sin_yaw, cos_yaw]]
        transform[:3, 3] = (self.offset_m[0], self.offset_m[1], self.height_m)
        transform.flags.writeable = False
        return transform

    def sole_pose_from_tag(self, tag_xy_m: np.ndarray, tag_yaw_rad: float) -> tuple[float, float, float]:
        """Sole pose (x, y, yaw) in the world of a flat foot whose tag is at ``tag_xy_m``, ``tag_yaw_rad``.

        Args:
            tag_xy_m: Tag centre (x, y) in the world [m].
            tag_yaw_rad: Angle from X_W to the tag's x axis [rad].

        Returns:
            (x [m], y [m], yaw [rad]) of the sole frame; yaw wrapped to (-pi, pi].
        """
        sole_yaw = wrap_angle(tag_yaw_rad - self.yaw_rad)
        cos_yaw, sin_yaw = math.cos(sole_yaw), math.sin(sole_yaw)
        offset_x, offset_y = self.offset_m
        x = float(tag_xy_m[0]) - (cos_yaw * offset_x - sin_yaw * offset_y)
        y = float(tag_xy_m[1]) - (sin_yaw * offset_x + cos_yaw * offset_y)
        return x, y, sole_yaw


@dataclass(frozen=True)
class FeetConfig:
    """Tags of both feet.

    Attributes:
        left: Left foot tag.
        right: Right foot tag.
        source: Where it was read from.
    """

    left: FootTag
    right: FootTag
    source: str = "<memory>"

    def foot(self, side: str) -> FootTag:
        """The tag of ``side`` ("left" or "right")."""
        if side not in SIDES:
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        return self.left if side == "left" else self.right

    def to_dict(self) -> dict[str, Any]:
        """The YAML mapping of the feet (what :func:`feet_from_dict` reads)."""
        return {
            "feet": {
                foot.side: {"id": foot.tag_id, "size_m": foot.size_m, "offset_m": list(foot.offset_m), "height_m": foot.height_m, "yaw_rad": foot.yaw_rad}
                for foot in self.feet
            }
        }

    @property
    def feet(self) -> tuple[FootTag, FootTag]:
        """(left, right)."""
        return (self.left, self.right)

    def check_apart_from_markers(self, layout: MarkerLayout) -> None:
        """Refuse a foot tag that carries a floor marker's ID: the marker would be seen as that foot.

        Raises:
            ConfigError: A foot's tag ID is also a marker of ``layout`` (fit or check marker).
        """
        for foot in self.feet:
            if foot.tag_id in layout.tag_ids:
                raise ConfigError(
                    f"the {foot.side} foot's tag ID {foot.tag_id} is also a floor marker of {layout.source}: "
                    "the marker would be taken for the foot; give each foot a tag ID that no marker has",
                    None if self.source == "<memory>" else self.source,
                    f"feet.{foot.side}.id",
                )


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (-pi, pi] [rad]."""
    return float(math.atan2(math.sin(angle_rad), math.cos(angle_rad)))


def _parse_foot(side: str, entry: Any, path: str | Path | None) -> FootTag:
    field = f"feet.{side}"
    if not isinstance(entry, dict):
        raise ConfigError("must be a mapping {id, size_m, offset_m, height_m, yaw_rad}", path, field)
    unknown = set(entry) - {"id", "size_m", "offset_m", "height_m", "yaw_rad"}
    if unknown:
        raise ConfigError(f"unknown keys {sorted(unknown)}; allowed: id, size_m, offset_m, height_m, yaw_rad", path, field)
    for key in ("id", "size_m", "offset_m", "height_m"):
        if key not in entry:
            raise ConfigError("missing key", path, f"{field}.{key}")
    tag_id, size_m = parse_tag_id_and_size(entry, path, field)
    offset = entry["offset_m"]
    if not isinstance(offset, (list, tuple)) or len(offset) != 2:
        raise ConfigError(f"must be [x, y] in metres, got {offset!r}", path, f"{field}.offset_m")
    offset_m = (_finite(offset[0], path, f"{field}.offset_m"), _finite(offset[1], path, f"{field}.offset_m"))
    height_m = _finite(entry["height_m"], path, f"{field}.height_m")
    if not 0.0 <= height_m < 1.0:
        raise ConfigError(f"must be a height above the sole in [0, 1) m, got {height_m}", path, f"{field}.height_m")
    yaw_rad = _finite(entry.get("yaw_rad", 0.0), path, f"{field}.yaw_rad")
    return FootTag(side, tag_id, size_m, offset_m, height_m, yaw_rad)


def feet_from_dict(data: Any, path: str | Path | None = None) -> FeetConfig:
    """Validate and build the foot-tag configuration from its YAML mapping.

    Raises:
        ConfigError: Missing foot, bad values, or both feet with the same ID.
    """
    if not isinstance(data, dict) or not isinstance(data.get("feet"), dict):
        raise ConfigError("expected a mapping 'feet' with 'left' and 'right'", path)
    feet = data["feet"]
    unknown = set(feet) - set(SIDES)
    if unknown:
        raise ConfigError(f"unknown feet {sorted(unknown)}; expected 'left' and 'right'", path, "feet")
    for side in SIDES:
        if side not in feet:
            raise ConfigError("missing foot", path, f"feet.{side}")
    left, right = (_parse_foot(side, feet[side], path) for side in SIDES)
    if left.tag_id == right.tag_id:
        raise ConfigError(f"both feet carry tag ID {left.tag_id}; each foot needs its own tag", path, "feet")
    return FeetConfig(left, right, str(path) if path is not None else "<memory>")


def load_feet(path: str | Path) -> FeetConfig:
    """Read and validate a feet YAML file.

    Raises:
        ConfigError: Missing file, invalid YAML or invalid content.
    """
    path = Path(path)
    return feet_from_dict(read_yaml(path, "feet file"), path)


def default_feet(resource: str = DEFAULT_FEET_RESOURCE) -> FeetConfig:
    """Shipped foot tags: by default configs/feet.yaml."""
    return feet_from_dict(yaml.safe_load(read_config_text(resource)), resource)
