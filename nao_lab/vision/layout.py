"""Floor marker layouts: tag36h11 reference markers at known world positions.

File format (YAML)::

    family: tag36h11
    markers:            # tag centre on the floor in world metres; yaw from X_W to the tag's x axis
      - {id: 0, size_m: 0.10, center_m: [0.0, 0.40], yaw_rad: 0.0}
      ...
    check_markers: []   # optional: held out of the fit, used only to report the error

``size_m`` is the edge of the black square. The tag frame is the detector's (see
:mod:`nao_lab.vision.tag36h11`): on the floor its normal points up.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import ConfigError
from nao_lab.vision.resources import read_config_text
from nao_lab.vision.tag36h11 import TAG36H11_CODE_COUNT, corners_in_tag_frame
from nao_lab.yaml_io import read_yaml

#: Shipped default layout for the walking area.
DEFAULT_LAYOUT_RESOURCE = "markers/default.yaml"
#: Fewest markers a layout must have for the floor fit.
MIN_FIT_MARKERS = 4
#: Smallest spread of the fit markers' centres across their main axis, over the spread along it.
MIN_SPREAD_RATIO = 0.05


@dataclass(frozen=True)
class FloorMarker:
    """One reference tag lying flat on the floor.

    Attributes:
        tag_id: tag36h11 ID.
        size_m: Edge of the black square [m].
        center_m: (x, y) of the tag centre in the world [m].
        yaw_rad: Angle from X_W to the tag's x axis [rad].
    """

    tag_id: int
    size_m: float
    center_m: tuple[float, float]
    yaw_rad: float = 0.0

    @property
    def transform_tag_to_world(self) -> np.ndarray:
        """4x4 pose of the tag frame (z up) in the world."""
        cos_yaw, sin_yaw = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        transform = np.eye(4)
        transform[:2, :2] = [[cos_yaw, -sin_yaw], [sin_yaw, cos_yaw]]
        transform[:2, 3] = self.center_m
        return transform

    def corners_in_world(self) -> np.ndarray:
        """(4, 3) detector-order corners in the world [m] (z = 0)."""
        transform = self.transform_tag_to_world
        return corners_in_tag_frame(self.size_m) @ transform[:3, :3].T + transform[:3, 3]


@dataclass(frozen=True)
class MarkerLayout:
    """The floor reference markers of a set-up.

    Attributes:
        family: Tag family (only "tag36h11").
        markers: Markers used for the fit.
        check_markers: Markers held out of the fit; used to report the error.
        source: Where the layout was read from.
    """

    family: str
    markers: tuple[FloorMarker, ...]
    check_markers: tuple[FloorMarker, ...] = ()
    source: str = "<memory>"

    @property
    def all_markers(self) -> tuple[FloorMarker, ...]:
        """Fit and check markers."""
        return self.markers + self.check_markers

    def marker(self, tag_id: int) -> FloorMarker:
        """The marker with ``tag_id``.

        Raises:
            KeyError: No such marker.
        """
        for marker in self.all_markers:
            if marker.tag_id == tag_id:
                return marker
        raise KeyError(tag_id)

    @property
    def tag_ids(self) -> set[int]:
        """IDs of all markers."""
        return {marker.tag_id for marker in self.all_markers}

    def to_dict(self) -> dict[str, Any]:
        """The YAML mapping of the layout."""

        def entry(marker: FloorMarker) -> dict[str, Any]:
            return {"id": marker.tag_id, "size_m": marker.size_m, "center_m": list(marker.center_m), "yaw_rad": marker.yaw_rad}

        return {"family": self.family, "markers": [entry(m) for m in self.markers], "check_markers": [entry(m) for m in self.check_markers]}

    def sha256(self) -> str:
        """Hash of the layout's content (not of its file's formatting)."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()


def _parse_marker(entry: Any, path: str | Path | None, field: str) -> FloorMarker:
    if not isinstance(entry, dict):
        raise ConfigError("each marker must be a mapping {id, size_m, center_m, yaw_rad}", path, field)
    unknown = set(entry) - {"id", "size_m", "center_m", "yaw_rad"}
    if unknown:
        raise ConfigError(f"unknown keys {sorted(unknown)}; allowed: id, size_m, center_m, yaw_rad", path, field)
    for key in ("id", "size_m", "center_m"):
        if key not in entry:
            raise ConfigError("missing key", path, f"{field}.{key}")
    tag_id, size_m = parse_tag_id_and_size(entry, path, field)
    center = entry["center_m"]
    if not isinstance(center, (list, tuple)) or len(center) != 2:
        raise ConfigError(f"must be [x, y] in metres, got {center!r}", path, f"{field}.center_m")
    center_m = (_finite(center[0], path, f"{field}.center_m"), _finite(center[1], path, f"{field}.center_m"))
    yaw_rad = _finite(entry.get("yaw_rad", 0.0), path, f"{field}.yaw_rad")
    return FloorMarker(tag_id, size_m, center_m, yaw_rad)


def parse_tag_id_and_size(entry: dict, path: str | Path | None, field: str) -> tuple[int, float]:
    """The ``id`` (a tag36h11 code) and ``size_m`` (> 0) of a tag entry, validated."""
    tag_id = entry["id"]
    if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id < TAG36H11_CODE_COUNT:
        raise ConfigError(f"must be an integer tag36h11 ID in 0..{TAG36H11_CODE_COUNT - 1}, got {tag_id!r}", path, f"{field}.id")
    size_m = _finite(entry["size_m"], path, f"{field}.size_m")
    if size_m <= 0:
        raise ConfigError(f"must be positive, got {size_m}", path, f"{field}.size_m")
    return tag_id, size_m


def _finite(value: Any, path: str | Path | None, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"must be a finite number, got {value!r}", path, field)
    return float(value)


def spread_ratio(points_xy: np.ndarray) -> float:
    """Spread of 2-D points across their main axis over the spread along it (0 = collinear)."""
    points = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    if len(points) < 3:
        return 0.0
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return float(singular[1] / singular[0]) if singular[0] > 0 else 0.0


def layout_from_dict(data: Any, path: str | Path | None = None) -> MarkerLayout:
    """Validate and build a layout from its YAML mapping.

    Raises:
        ConfigError: Wrong family, fewer than 4 markers, duplicate IDs, bad values, or collinear
            fit markers.
    """
    if not isinstance(data, dict):
        raise ConfigError("a marker layout must be a mapping with 'family' and 'markers'", path)
    unknown = set(data) - {"family", "markers", "check_markers"}
    if unknown:
        raise ConfigError(f"unknown keys {sorted(unknown)}; allowed: family, markers, check_markers", path)
    family = data.get("family", "tag36h11")
    if family != "tag36h11":
        raise ConfigError(f"only the tag36h11 family is supported, got {family!r}", path, "family")
    raw_markers = data.get("markers")
    if not isinstance(raw_markers, list):
        raise ConfigError("must be a list of markers", path, "markers")
    raw_checks = data.get("check_markers") or []
    if not isinstance(raw_checks, list):
        raise ConfigError("must be a list of markers", path, "check_markers")
    markers = tuple(_parse_marker(entry, path, f"markers[{i}]") for i, entry in enumerate(raw_markers))
    checks = tuple(_parse_marker(entry, path, f"check_markers[{i}]") for i, entry in enumerate(raw_checks))
    if len(markers) < MIN_FIT_MARKERS:
        raise ConfigError(f"the floor fit needs at least {MIN_FIT_MARKERS} markers, the layout has {len(markers)}", path, "markers")
    seen: set[int] = set()
    for marker in markers + checks:
        if marker.tag_id in seen:
            raise ConfigError(f"duplicate marker ID {marker.tag_id}: every marker needs its own ID", path, "markers")
        seen.add(marker.tag_id)
    ratio = spread_ratio(np.array([m.center_m for m in markers]))
    if ratio < MIN_SPREAD_RATIO:
        raise ConfigError(
            f"the fit markers are (nearly) collinear (spread ratio {ratio:.3f} < {MIN_SPREAD_RATIO}); place them around the walking area, not on one line",
            path,
            "markers",
        )
    return MarkerLayout(str(family), markers, checks, str(path) if path is not None else "<memory>")


def load_layout(path: str | Path) -> MarkerLayout:
    """Read and validate a marker layout YAML file.

    Raises:
        ConfigError: Missing file, invalid YAML or an invalid layout.
    """
    path = Path(path)
    return layout_from_dict(read_yaml(path, "marker layout file"), path)


def default_layout() -> MarkerLayout:
    """The shipped default layout of the walking area (configs/markers/default.yaml)."""
    return layout_from_dict(yaml.safe_load(read_config_text(DEFAULT_LAYOUT_RESOURCE)), DEFAULT_LAYOUT_RESOURCE)
