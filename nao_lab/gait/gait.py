"""A gait: the Bezier coefficients of f(s) (Eq. 11) for one step, and its mirror.

A gait file describes a step on the ``stance`` foot; the other foot's steps mirror it
(y, roll and yaw change sign, left and right joints swap), so left and right steps are
one gait. The phase θ = x_b - x_st runs from ``theta_start_m`` right after an impact to
``theta_end_m`` right before the next one (the paper's θ^+ and θ^-), and
s = (θ - θ_start) / (θ_end - θ_start).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from nao_lab.errors import ConfigError, UnknownJointError
from nao_lab.gait.bezier import bezier, bezier_derivatives
from nao_lab.model.joints import joint_index, mirror_joint_name, mirror_joint_sign
from nao_lab.model.output_names import F_NAMES
from nao_lab.yaml_io import read_yaml


def _mirror_permutation_and_signs() -> tuple[np.ndarray, np.ndarray]:
    """Row permutation and signs that mirror f: mirrored[i] = sign[i] * f[perm[i]]."""
    lateral = {"y_b", "roll_b", "y_sw", "roll_sw", "yaw_sw"}
    permutation, signs = [], []
    for i, name in enumerate(F_NAMES):
        if name.startswith("q_"):
            joint = name[2:]
            permutation.append(F_NAMES.index("q_" + mirror_joint_name(joint)))
            signs.append(mirror_joint_sign(joint))
        else:
            permutation.append(i)
            signs.append(-1.0 if name in lateral else 1.0)
    return np.array(permutation), np.array(signs)


_MIRROR_PERMUTATION, _MIRROR_SIGNS = _mirror_permutation_and_signs()


def mirror_f(values: np.ndarray) -> np.ndarray:
    """Mirror f-space values across the sagittal plane.

    ``values`` has its rows in F_NAMES order and any trailing shape (a vector, or the
    Bezier coefficient matrix: the mirror is linear, so it applies to coefficients too).
    """
    values = np.asarray(values, dtype=float)
    signs = _MIRROR_SIGNS.reshape((-1,) + (1,) * (values.ndim - 1))
    return signs * values[_MIRROR_PERMUTATION]


@dataclass(frozen=True)
class Gait:
    """One step of a periodic gait.

    Attributes:
        name: Gait name.
        stance: The stance side the coefficients describe ("left" or "right").
        coefficients: Bezier coefficients a_k, shape (22, M + 1), rows in F_NAMES order.
        theta_start_m: θ right after an impact (s = 0) [m].
        theta_end_m: θ right before the next impact (s = 1) [m].
        source: File the gait was read from, if any.
    """

    name: str
    stance: str
    coefficients: np.ndarray
    theta_start_m: float
    theta_end_m: float
    source: Path | None = None

    @property
    def order(self) -> int:
        """Bezier order M."""
        return self.coefficients.shape[1] - 1

    @property
    def step_length_m(self) -> float:
        """Distance the base travels in one step, and between successive footholds [m]."""
        return self.theta_end_m - self.theta_start_m

    def coefficients_for(self, stance: str) -> np.ndarray:
        """Coefficients of a step on ``stance``: the file's own or their mirror."""
        return self.coefficients if stance == self.stance else mirror_f(self.coefficients)

    def phase(self, theta_m: float) -> float:
        """Normalised phase s of θ, clamped into [0, 1]."""
        return float(np.clip((theta_m - self.theta_start_m) / self.step_length_m, 0.0, 1.0))

    def f(self, stance: str, s: float) -> np.ndarray:
        """f(s) in R^22 for a step on ``stance``."""
        return bezier(self.coefficients_for(stance), s)

    def f_derivatives(self, stance: str, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, df/ds, d2f/ds2) for a step on ``stance``."""
        return bezier_derivatives(self.coefficients_for(stance), s)

    def nominal_foot_y_m(self, side: str) -> float:
        """Nominal lateral foothold of the ``side`` foot in W [m], from the landing pose."""
        swing_landing_y = float(self.f(self.stance, 1.0)[F_NAMES.index("y_sw")])
        other = "right" if self.stance == "left" else "left"
        return swing_landing_y if side == other else -swing_landing_y

    def digest(self) -> str:
        """SHA-256 of the gait's numbers, for trial metadata."""
        blob = np.concatenate([[self.theta_start_m, self.theta_end_m], self.coefficients.ravel()]).tobytes()
        return hashlib.sha256(self.stance.encode() + blob).hexdigest()

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """The gait as a YAML-ready mapping."""
        return {
            "name": self.name,
            "order": self.order,
            "stance": self.stance,
            "theta_start_m": float(self.theta_start_m),
            "theta_end_m": float(self.theta_end_m),
            "coefficients": {n: [round(float(v), 9) for v in row] for n, row in zip(F_NAMES, self.coefficients)},
        }

    def save(self, path: str | Path, header: str = "") -> None:
        """Write the gait as YAML, with an optional comment header."""
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)
        comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
        Path(path).write_text(comment + text)


def load_gait(path: str | Path) -> Gait:
    """Read and validate a gait file.

    Raises:
        ConfigError: The file is missing, not YAML, or a field is wrong; the message names the
            file and the field.
    """
    path = Path(path)
    return gait_from_dict(read_yaml(path, "gait file"), path)


def gait_from_dict(raw: object, path: Path | None = None) -> Gait:
    """Validate a gait mapping (as read from YAML)."""
    if not isinstance(raw, dict):
        raise ConfigError("a gait file must be a mapping with name, order, stance, theta_start_m, theta_end_m, coefficients", path=path)
    known = {"name", "order", "stance", "theta_start_m", "theta_end_m", "coefficients"}
    for key in raw:
        if key not in known:
            raise ConfigError(f"unknown field; expected one of {', '.join(sorted(known))}", path=path, field=str(key))
    for key in known:
        if key not in raw:
            raise ConfigError("missing field", path=path, field=key)
    order = raw["order"]
    if not isinstance(order, int) or isinstance(order, bool) or order < 1:
        raise ConfigError(f"order must be a positive integer, got {order!r}", path=path, field="order")
    stance = raw["stance"]
    if stance not in ("left", "right"):
        raise ConfigError(f"stance must be 'left' or 'right', got {stance!r}", path=path, field="stance")
    thetas = {}
    for key in ("theta_start_m", "theta_end_m"):
        value = raw[key]
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value):
            raise ConfigError(f"must be a finite number [m], got {value!r}", path=path, field=key)
        thetas[key] = float(value)
    if thetas["theta_end_m"] <= thetas["theta_start_m"]:
        raise ConfigError("theta_end_m must exceed theta_start_m (the base moves forward during a step)", path=path, field="theta_end_m")
    table = raw["coefficients"]
    if not isinstance(table, dict):
        raise ConfigError("must map each output name to its list of Bezier coefficients", path=path, field="coefficients")
    rows = []
    for name in table:
        if name not in F_NAMES:
            if isinstance(name, str) and name.startswith("q_"):
                try:
                    joint_index(name[2:])
                except UnknownJointError as error:
                    raise ConfigError(str(error), path=path, field=f"coefficients.{name}") from None
                raise ConfigError(f"joint '{name[2:]}' is a leg joint; only the upper body is an output", path=path, field=f"coefficients.{name}")
            raise ConfigError(f"unknown output; outputs are: {', '.join(F_NAMES)}", path=path, field=f"coefficients.{name}")
    for name in F_NAMES:
        if name not in table:
            raise ConfigError("missing output", path=path, field=f"coefficients.{name}")
        row = table[name]
        if not isinstance(row, list) or len(row) != order + 1:
            got = len(row) if isinstance(row, list) else type(row).__name__
            raise ConfigError(f"needs {order + 1} coefficients (order {order}), got {got}", path=path, field=f"coefficients.{name}")
        try:
            values = [float(v) for v in row]
        except (TypeError, ValueError):
            raise ConfigError("coefficients must be numbers", path=path, field=f"coefficients.{name}") from None
        if not np.all(np.isfinite(values)):
            raise ConfigError("coefficients must be finite", path=path, field=f"coefficients.{name}")
        rows.append(values)
    name = raw["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError("must be a non-empty string", path=path, field="name")
    return Gait(name=name, stance=stance, coefficients=np.array(rows), source=path, **thetas)
