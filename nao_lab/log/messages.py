"""nao-lab's own log messages, each declared once: a frozen dataclass per message.

From one declaration come the message's JSON Schema (:meth:`Message.json_schema`, registered
with its MCAP channel), its writer (:meth:`Message.to_message`, the dict the recorder encodes
as JSON) and its reader (:meth:`Message.from_message`, what :mod:`nao_lab.log.trial_log`
parses a logged dict with). A field's Python type says its JSON type; ``Annotated`` metadata
adds its JSON Schema keywords (a description, a minimum, ...):

=======================  ==========================================  ======================
field type               JSON Schema                                 in the message
=======================  ==========================================  ======================
``Stamp``                Foxglove's ``time`` ``{sec, nsec}``         ``stamp_ns``: ``timestamp``
``int`` ``float``        integer, number                             int(), float()
``bool`` ``str``         boolean, string
``Literal[...]``         ``enum``
``tuple[T, ...]``        array of T                                  a list
a :class:`Part`          an object of its fields                     a dict
``T | None``             T or null (required)                        None is null
=======================  ==========================================  ======================

A field typed ``T | None`` with a default is optional: the schema has T and does not require
it, and None leaves it out of the message (``T | None`` without a default is required, and
null when None). Other defaults serve the writers only: those fields are required. Every object forbids unknown fields, so validation catches a typo. The writer
does no validation (it is on the trial's 50 Hz path); the recorder's ``validate`` option and
the tests check messages against the schemas.

Older logs may lack a field a message now requires: :class:`ReadDefault` in its metadata is
what the reader takes for it then.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, Union

import numpy as np

from nao_lab.math.rotations import quaternion_from_rotation, rotation_from_quaternion, tilt_from_roll_pitch
from nao_lab.naoqi.names import BODY_NAMES

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

SIDES = ("left", "right")
Side = Annotated[Literal["left", "right"], {"description": "left or right"}]
#: NAOqi body joint names (``ALMotion.getBodyNames("Body")``): the only names a joint message
#: may carry, so that a log cannot hold a misspelt joint.
JointNames = Annotated[tuple[Literal[BODY_NAMES], ...], {"uniqueItems": True, "description": "NAOqi joint names"}]


class Stamp(int):
    """Marker type of a message's ``timestamp`` field: a time [ns since the UTC epoch],
    logged as Foxglove's ``{sec, nsec}``. Annotate it with its description."""


def timestamp(stamp_ns: int) -> dict[str, int]:
    """Foxglove time ``{sec, nsec}`` of ``stamp_ns`` [ns since the UTC epoch]."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def stamp_ns_from_timestamp(time: Mapping[str, int]) -> int:
    """Inverse of :func:`timestamp`: nanoseconds from ``{sec, nsec}``."""
    return int(time["sec"]) * 1_000_000_000 + int(time["nsec"])


@dataclass(frozen=True)
class ReadDefault:
    """Field metadata: the value the reader takes when a logged message lacks the field
    (logs written before the field existed)."""

    value: Any


_MISSING = object()


@dataclass(frozen=True)
class _Codec:
    """How one field goes into a message and comes out of one."""

    key: str
    attribute: str
    encode: Callable[[Any], Any]
    decode: Callable[[Any], Any]
    omit_none: bool
    read_default: Any


def _identity(value: Any) -> Any:
    return value


def _floats(values: Any) -> list[float]:
    return np.asarray(values, dtype=float).ravel().tolist()


def _time_schema(description: str | None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "object", "title": "time"}
    if description is not None:
        schema["description"] = description
    schema.update(
        properties={"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
        required=["sec", "nsec"],
        additionalProperties=False,
    )
    return schema


_PRIMITIVES: dict[type, tuple[str, Callable[[Any], Any]]] = {bool: ("boolean", bool), int: ("integer", int), float: ("number", float), str: ("string", str)}


def _split_annotated(annotation: Any) -> tuple[Any, dict[str, Any], Any]:
    """(type, JSON Schema keywords, read default) of a field's annotation."""
    keywords: dict[str, Any] = {}
    read_default = _MISSING
    if typing.get_origin(annotation) is Annotated:
        annotation, *metadata = typing.get_args(annotation)
        for item in metadata:
            if isinstance(item, ReadDefault):
                read_default = item.value
            else:
                keywords.update(item)
    return annotation, keywords, read_default


def _type_codec(annotation: Any) -> tuple[dict[str, Any], Callable[[Any], Any], Callable[[Any], Any]]:
    """(JSON Schema, encoder, decoder) of a type (its ``Annotated`` keywords merged)."""
    annotation, keywords, _ = _split_annotated(annotation)
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is Stamp:
        return _time_schema(keywords.get("description")), timestamp, stamp_ns_from_timestamp
    if annotation in _PRIMITIVES:
        name, convert = _PRIMITIVES[annotation]
        return {"type": name, **keywords}, convert, convert
    if origin is Literal:
        convert = str if all(isinstance(arg, str) for arg in args) else _identity
        return {"enum": list(args), **keywords}, convert, convert
    if origin is tuple:
        if len(args) != 2 or args[1] is not Ellipsis:
            raise TypeError(f"a message's tuple is tuple[T, ...], not {annotation}")
        items, encode_item, decode_item = _type_codec(args[0])
        if encode_item is float:  # the hot path's arrays: numpy's tolist() is the fast way to floats
            return {"type": "array", "items": items, **keywords}, _floats, lambda values: tuple(float(v) for v in values)
        if encode_item in (int, bool, str):
            convert = encode_item
            return {"type": "array", "items": items, **keywords}, lambda values: [convert(v) for v in values], lambda values: tuple(convert(v) for v in values)
        encode = (lambda values: list(values)) if encode_item is _identity else (lambda values: [encode_item(v) for v in values])
        return {"type": "array", "items": items, **keywords}, encode, lambda values: tuple(decode_item(v) for v in values)
    if origin in (Union, types.UnionType) and type(None) in args:
        (inner,) = (arg for arg in args if arg is not type(None))
        schema, encode, decode = _type_codec(inner)
        if set(schema) - {"description"} == {"type"}:
            nullable = {**schema, "type": [schema["type"], "null"], **keywords}
        else:
            nullable = {"oneOf": [{**schema, **keywords}, {"type": "null"}]}
        return nullable, (lambda value: None if value is None else encode(value)), (lambda value: None if value is None else decode(value))
    if isinstance(annotation, type) and issubclass(annotation, Part):
        return {**annotation.object_schema(), **keywords}, annotation.to_message, annotation.from_message
    raise TypeError(f"no JSON type for a message field of type {annotation!r}")


class Part:
    """A dataclass that is an object of a message (a tag's detection, a pose, ...).

    Class attributes:
        TITLE: Its schema's title (Foxglove's type name for Foxglove's shapes), or None.
        DESCRIPTION: Its schema's description, or None.
    """

    TITLE: ClassVar[str | None] = None
    DESCRIPTION: ClassVar[str | None] = None
    _codecs: ClassVar[tuple[_Codec, ...]]
    _schema: ClassVar[dict[str, Any]]

    __slots__ = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._codecs = ()  # built on first use, once the dataclass decorator has run

    @classmethod
    def _prepare(cls) -> None:
        hints = typing.get_type_hints(cls, include_extras=True)
        codecs, properties, required = [], {}, []
        for field in dataclasses.fields(cls):  # type: ignore[arg-type]
            annotation = hints[field.name]
            bare, _, read_default = _split_annotated(annotation)
            key = "timestamp" if field.name == "stamp_ns" else field.name
            optional = field.default is not dataclasses.MISSING and _is_optional(bare)
            schema, encode, decode = _type_codec(_without_none(annotation) if optional else annotation)
            if optional and read_default is _MISSING:
                read_default = field.default
            properties[key] = schema
            if not optional:
                required.append(key)
            codecs.append(_Codec(key, field.name, encode, decode, optional, read_default))
        schema: dict[str, Any] = {}
        if cls.TITLE is not None:
            schema["title"] = cls.TITLE
        if cls.DESCRIPTION is not None:
            schema["description"] = cls.DESCRIPTION
        schema.update(type="object", properties=properties, required=required, additionalProperties=False)
        cls._schema, cls._codecs = schema, tuple(codecs)

    @classmethod
    def _prepared(cls) -> tuple[_Codec, ...]:
        if not cls._codecs:
            cls._prepare()
        return cls._codecs

    @classmethod
    def object_schema(cls) -> dict[str, Any]:
        """Its JSON Schema as an object inside a message (a fresh copy)."""
        cls._prepared()
        return _copy(cls._schema)

    def to_message(self) -> dict[str, Any]:
        """The JSON-ready dict of it (numpy values become Python ints and floats)."""
        codecs = self._codecs or type(self)._prepared()
        message = {}
        for codec in codecs:
            value = getattr(self, codec.attribute)
            if value is None and codec.omit_none:
                continue
            message[codec.key] = codec.encode(value)
        return message

    @classmethod
    def read_keys(cls) -> tuple[str, ...]:
        """The keys :meth:`from_message` cannot do without (those older logs did not lack)."""
        return tuple(codec.key for codec in cls._prepared() if codec.read_default is _MISSING)

    @classmethod
    def from_message(cls, message: Mapping[str, Any]) -> Any:
        """It, read from a logged dict (unknown keys ignored).

        Raises:
            KeyError: The message lacks a required field that older logs did not lack.
            TypeError, ValueError: A field does not have its type.
        """
        codecs = cls._codecs or cls._prepared()
        values = {}
        for codec in codecs:
            raw = message.get(codec.key, _MISSING)
            if raw is _MISSING:
                if codec.read_default is _MISSING:
                    raise KeyError(codec.key)
                values[codec.attribute] = codec.read_default
            else:
                values[codec.attribute] = codec.decode(raw)
        return cls(**values)


def _is_optional(annotation: Any) -> bool:
    return typing.get_origin(annotation) in (Union, types.UnionType) and type(None) in typing.get_args(annotation)


def _without_none(annotation: Any) -> Any:
    """``T`` of ``Annotated[T | None, ...]``, its metadata kept."""
    bare, keywords, read_default = _split_annotated(annotation)
    (inner,) = (arg for arg in typing.get_args(bare) if arg is not type(None))
    metadata = [keywords] if keywords else []
    if read_default is not _MISSING:
        metadata.append(ReadDefault(read_default))
    return Annotated[(inner, *metadata)] if metadata else inner


class Message(Part):
    """A message of its own MCAP channel: a part whose schema is a whole JSON Schema document.

    Class attributes:
        TITLE: Its schema's name ("nao_lab.Phase"), the MCAP schema record's name.
    """

    __slots__ = ()
    TITLE: ClassVar[str]

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """Its JSON Schema (draft 2020-12), as the log registers it with the channel."""
        return {"$schema": JSON_SCHEMA_DIALECT, **cls.object_schema()}

    @classmethod
    def build(cls, *args: Any, **kwargs: Any) -> dict[str, Any]:
        """The message dict of ``cls(*args, **kwargs)``: the builder the writers call."""
        return cls(*args, **kwargs).to_message()


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------------
# Parts.


@dataclass(frozen=True, slots=True)
class Vector3(Part):
    """foxglove.Vector3's shape (a position [m], a force [N], ...)."""

    TITLE = "foxglove.Vector3"

    x: float
    y: float
    z: float

    @classmethod
    def of(cls, values: Any) -> Vector3:
        """Of a 3-vector."""
        x, y, z = np.asarray(values, dtype=float).reshape(3).tolist()
        return cls(x, y, z)

    def array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])


@dataclass(frozen=True, slots=True)
class Quaternion(Part):
    """foxglove.Quaternion's shape: a rotation, unit and with w >= 0 as written."""

    TITLE = "foxglove.Quaternion"

    x: float
    y: float
    z: float
    w: float

    @classmethod
    def of(cls, rotation: Any) -> Quaternion:
        """Of a 3x3 rotation matrix."""
        x, y, z, w = quaternion_from_rotation(np.asarray(rotation, dtype=float)).tolist()
        return cls(x, y, z, w)


@dataclass(frozen=True, slots=True)
class Pose(Part):
    """foxglove.Pose's shape: a frame's position [m] and orientation in another."""

    TITLE = "foxglove.Pose"

    position: Annotated[Vector3, {"description": "Point denoting position in 3D space [m]"}]
    orientation: Annotated[Quaternion, {"description": "Quaternion denoting orientation in 3D space"}]

    @classmethod
    def of(cls, transform_4x4: Any) -> Pose:
        """Of a 4x4 homogeneous transform.

        Raises:
            ValueError: It is not 4x4.
        """
        transform = np.asarray(transform_4x4, dtype=float)
        if transform.shape != (4, 4):
            raise ValueError(f"expected a 4x4 homogeneous transform, got shape {transform.shape}")
        x, y, z = transform[:3, 3].tolist()
        return cls(Vector3(x, y, z), Quaternion.of(transform[:3, :3]))

    def transform(self) -> np.ndarray:
        """Its 4x4 homogeneous transform (the quaternion normalised first)."""
        transform = np.eye(4)
        q = self.orientation
        transform[:3, :3] = rotation_from_quaternion([q.x, q.y, q.z, q.w])
        transform[:3, 3] = self.position.array()
        return transform


@dataclass(frozen=True, slots=True)
class Point2(Part):
    """A point in the image (u, v) [px]."""

    x: float
    y: float

    @classmethod
    def of(cls, xy: Any) -> Point2:
        x, y = np.asarray(xy, dtype=float).reshape(2).tolist()
        return cls(x, y)


@dataclass(frozen=True, slots=True)
class TagDetection(Part):
    """One AprilTag in a frame."""

    tag_id: Annotated[int, {"minimum": 0}]
    family: str
    center_px: Point2
    corners_px: Annotated[tuple[Point2, ...], {"minItems": 4, "maxItems": 4}]
    decision_margin: float
    hamming: Annotated[int, {"minimum": 0}]

    @classmethod
    def of(cls, tag_id: int, family: str, center_px: Any, corners_px: Any, decision_margin: float, hamming: int) -> TagDetection:
        """Of a detection: its centre (u, v) and 4x2 corners [px], the detector's decision
        margin and its corrected bit errors."""
        corners = tuple(Point2(u, v) for u, v in np.asarray(corners_px, dtype=float).reshape(4, 2).tolist())
        return cls(tag_id, family, Point2.of(center_px), corners, decision_margin, hamming)


@dataclass(frozen=True, slots=True)
class FootOnFloor(Part):
    """A sole's planar pose in the world [m, rad], from its tag."""

    DESCRIPTION = "A sole's planar pose on the floor, from its tag through the calibration"

    side: Side
    tag_id: Annotated[int, {"minimum": 0}]
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class Contacts(Part):
    """The floor's push on the soles in a physics simulation."""

    DESCRIPTION = "The floor's push on the soles (physics simulations only)"

    left_force_n: Annotated[Vector3, {"description": "Contact force on the left sole, world axes [N]"}]
    right_force_n: Annotated[Vector3, {"description": "Contact force on the right sole, world axes [N]"}]
    zmp_m: Annotated[Vector3 | None, {"description": "ZMP on the floor (z = 0) [m]"}]


@dataclass(frozen=True, slots=True)
class RobotCall(Part):
    """One call to the robot's SDK."""

    method: Annotated[str, {"description": "Service.method, e.g. ALMotion.setAngles"}]
    issued: Annotated[Stamp, {"description": "When the call was issued"}]
    latency_ms: Annotated[float, {"minimum": 0, "description": "Time until the reply [ms]"}]
    ok: Annotated[bool, {"description": "False when the call failed or missed its deadline"}]


# ---------------------------------------------------------------------------------------------
# The messages.


@dataclass(frozen=True, slots=True)
class Phase(Message):
    """/control/phase: the gait's phase at a tick."""

    TITLE = "nao_lab.Phase"
    DESCRIPTION = "Gait phase: theta = x_b - x_st, its normalised s, the stance foot and the step index"

    stamp_ns: Annotated[Stamp, {"description": "Time of the phase"}]
    theta_m: Annotated[float, {"description": "theta = x_b - x_st [m]"}, ReadDefault(float("nan"))]
    s: Annotated[float, {"description": "Normalised phase, 0 at step start, 1 at impact"}]
    stance: Side
    step_index: Annotated[int, {"minimum": 0}]
    source: Annotated[Literal["state", "time"], {"description": "state: theta from the base estimate; time: theta_d fallback"}] = "state"


@dataclass(frozen=True, slots=True)
class BaseEstimate(Message):
    """/estimate/base: the base (torso) position p_b at a tick's joint reading."""

    TITLE = "nao_lab.BaseEstimate"
    DESCRIPTION = "Base (torso) position p_b: stance sole pose from vision composed with FK(stance sole -> torso)"

    stamp_ns: Annotated[Stamp, {"description": "Capture time of the frame the estimate derives from"}]
    frame_id: Annotated[str, {"description": "World frame"}] = dataclasses.field(default="world", kw_only=True)
    position_m: Annotated[Vector3, {"description": "Torso position in the world [m]"}]
    yaw_rad: Annotated[float, {"description": "Torso yaw in the world [rad]"}]
    stance: Side
    mode: Annotated[
        Literal["vision", "extrapolated", "lost", "state"],
        {
            "description": "Fresh vision, held/extrapolated after a lost tag, lost (time-phase fallback), "
            "or the full state (the full-order simulation's controller)"
        },
    ]
    vision_age_ms: Annotated[float, {"minimum": 0, "description": "Age of the last tag sighting [ms]"}]

    @classmethod
    def build(
        cls, stamp_ns: int, position_base_in_world_m: Any, yaw_rad: float, stance: str, mode: str, vision_age_ms: float, frame_id: str = "world"
    ) -> dict[str, Any]:
        """The message of p_b (x, y, z) [m] and the estimator's yaw [rad], stance, mode and
        sighting age [ms], stamped at the frame it derives from [ns]."""
        return cls(stamp_ns, Vector3.of(position_base_in_world_m), yaw_rad, stance, mode, vision_age_ms, frame_id=frame_id).to_message()


@dataclass(frozen=True, slots=True)
class ControlStatus(Message):
    """/control/status: one control tick's IK effort and timing."""

    TITLE = "nao_lab.ControlStatus"
    DESCRIPTION = "Status of one control tick: IK effort and tick timing"

    stamp_ns: Annotated[Stamp, {"description": "Deadline of the tick"}]
    tick_index: Annotated[int, {"minimum": 0}]
    ik_iterations: Annotated[int, {"minimum": 0}]
    ik_residual: Annotated[float, {"minimum": 0, "description": "Output residual norm at the IK solution"}]
    ik_converged: bool
    lateness_ms: Annotated[float, {"description": "Wake-up lateness after the tick's deadline [ms]"}]
    tick_duration_ms: Annotated[float, {"minimum": 0, "description": "Compute time of the tick [ms]"}]
    overruns: Annotated[int, {"minimum": 0, "description": "Overrun ticks so far"}]
    #: Optional in the schema: logs from before format 2 have none (read as ()); the writer always writes it.
    frame_to_command_ms: Annotated[tuple[float, ...] | None, {"description": "From each frame this tick used, its capture, to the command [ms]"}] = ()


def _same_length(names: tuple[str, ...], values: list[float], what: str, of: str = "values") -> None:
    if len(names) != len(values):
        raise ValueError(f"{what}: {len(names)} names but {len(values)} {of}")


@dataclass(frozen=True, slots=True)
class ControlOutputs(Message):
    """/control/desired (h_d and its rate) and /control/actual (h_c)."""

    TITLE = "nao_lab.ControlOutputs"
    DESCRIPTION = "A vector of controlled outputs: h_d (desired) or h_c (actual), named component by component"

    stamp_ns: Annotated[Stamp, {"description": "Time of the outputs"}]
    #: Logs from before the names were logged read as () (h_d's first two are x_b, y_b).
    names: Annotated[tuple[str, ...], {"description": "Output names (x_b, y_b, z_b, roll_b, ...)"}, ReadDefault(())]
    values: Annotated[tuple[float, ...], {"description": "Output values [m] or [rad], in the order of names"}]
    rates: Annotated[tuple[float, ...], {"description": "Output rates [m/s] or [rad/s], in the order of names; may be empty"}] = ()

    @classmethod
    def build(cls, stamp_ns: int, names: Any, values: Any, rates: Any = None) -> dict[str, Any]:
        """The message of outputs [m] or [rad] (and their rates, or None) by name.

        Raises:
            ValueError: The names and the values (or the rates) differ in number.
        """
        names, values = tuple(str(n) for n in names), _floats(values)
        _same_length(names, values, "control outputs")
        rates_list: list[float] = []
        if rates is not None:
            rates_list = _floats(rates)
            _same_length(names, rates_list, "control output rates")
        return cls(stamp_ns, names, values, rates_list).to_message()


@dataclass(frozen=True, slots=True)
class ControlError(Message):
    """/control/error: h_d - h_c and the global position error along the path."""

    TITLE = "nao_lab.ControlError"
    DESCRIPTION = "Output error h_d - h_c and the global position error along the path"

    stamp_ns: Annotated[Stamp, {"description": "Time of the error"}]
    names: Annotated[tuple[str, ...], {"description": "Output names"}]
    values: Annotated[tuple[float, ...], {"description": "h_d - h_c [m] or [rad], in the order of names"}]
    norm: Annotated[float, {"minimum": 0, "description": "Euclidean norm of values"}]
    x_b_m: Annotated[float, {"description": "Base x along the path X_W [m]"}]
    x_d_m: Annotated[float, {"description": "Desired x_d(t) [m]"}]
    x_error_m: Annotated[float, {"description": "x_b - x_d [m]"}]

    @classmethod
    def build(cls, stamp_ns: int, names: Any, error: Any, x_b_m: float, x_d_m: float) -> dict[str, Any]:
        """The message of h_d - h_c by name and of x_b, x_d [m] (the norm and x_b - x_d computed).

        Raises:
            ValueError: The names and the values differ in number.
        """
        names, values = tuple(str(n) for n in names), _floats(error)
        _same_length(names, values, "control error")
        x_b_m, x_d_m = float(x_b_m), float(x_d_m)
        return cls(stamp_ns, names, values, math.hypot(*values), x_b_m, x_d_m, x_b_m - x_d_m).to_message()


@dataclass(frozen=True, slots=True)
class JointTargets(Message):
    """/robot/joint_targets: q_d as sent to the robot."""

    TITLE = "nao_lab.JointTargets"
    DESCRIPTION = "Joint targets q_d sent to the robot"

    stamp_ns: Annotated[Stamp, {"description": "Time the targets were computed"}]
    names: JointNames
    positions_rad: Annotated[tuple[float, ...], {"description": "Target angles [rad], in the order of names"}]
    clamped: Annotated[tuple[bool, ...], {"description": "Clamped to a limit"}]

    @classmethod
    def build(cls, stamp_ns: int, names: Any, positions_rad: Any, clamped: Any = None) -> dict[str, Any]:
        """The message of q_d [rad] by NAOqi name; ``clamped`` flags targets cut at a limit (None: none).

        Raises:
            ValueError: The names, the angles and the flags differ in number.
        """
        names, values = tuple(str(n) for n in names), _floats(positions_rad)
        _same_length(names, values, "joint targets")
        flags = [False] * len(names) if clamped is None else np.asarray(clamped, dtype=bool).ravel().tolist()
        _same_length(names, flags, "joint targets", "clamp flags")
        return cls(stamp_ns, names, values, flags).to_message()


@dataclass(frozen=True, slots=True)
class JointStates(Message):
    """/robot/joint_states: a joint reading (and its motors' temperatures, where the robot reports them)."""

    TITLE = "nao_lab.JointStates"
    DESCRIPTION = "Measured joint angles"

    stamp_ns: Annotated[Stamp, {"description": "Time the angles were measured"}]
    names: JointNames
    positions_rad: Annotated[tuple[float, ...], {"description": "Measured angles [rad], in the order of names"}]
    temperatures_c: Annotated[
        tuple[float, ...] | None, {"description": "Joint motor temperatures [deg C], in the order of names (robots that report them)"}
    ] = None

    @classmethod
    def build(cls, joint_state: Any) -> dict[str, Any]:
        """The message of a :class:`nao_lab.robot.robot.JointState` (stamp_ns, names,
        positions_rad, and its motors' temperatures_c when it carries them).

        Raises:
            ValueError: The names and the angles (or the temperatures) differ in number.
        """
        names, values = tuple(str(n) for n in joint_state.names), _floats(joint_state.positions_rad)
        _same_length(names, values, "joint states")
        temperatures_c = getattr(joint_state, "temperatures_c", None)
        if temperatures_c is not None:
            temperatures_c = _floats(temperatures_c)
            _same_length(names, temperatures_c, "joint temperatures")
        return cls(joint_state.stamp_ns, names, values, temperatures_c).to_message()


@dataclass(frozen=True, slots=True)
class BodySensors(Message):
    """/robot/body_sensors: the inertial unit's torso angles and the feet's pressure, read with the joints."""

    TITLE = "nao_lab.BodySensors"
    DESCRIPTION = "The robot's inertial unit and foot pressure sensors, read with the joints"

    stamp_ns: Annotated[Stamp, {"description": "Time of the reading"}]
    torso_roll_rad: Annotated[float | None, {"description": "Inertial unit AngleX: torso roll from vertical [rad]"}] = None
    torso_pitch_rad: Annotated[float | None, {"description": "Inertial unit AngleY: torso pitch from vertical [rad]"}] = None
    tilt_rad: Annotated[float | None, {"minimum": 0, "description": "Torso tilt from vertical of those two angles [rad]"}] = None
    left_foot_kg: Annotated[float | None, {"description": "Left foot FSR total weight [kg]"}] = None
    right_foot_kg: Annotated[float | None, {"description": "Right foot FSR total weight [kg]"}] = None

    @classmethod
    def build(cls, joint_state: Any) -> dict[str, Any] | None:
        """The message of a JointState's inertial unit and foot pressure readings; None when
        it carries neither."""
        angles, weights = joint_state.torso_angles_rad, joint_state.foot_weight_kg
        if angles is None and weights is None:
            return None
        roll = pitch = tilt = left = right = None
        if angles is not None:
            roll, pitch = (float(v) for v in angles)
            tilt = tilt_from_roll_pitch(roll, pitch)
        if weights is not None:
            left, right = (float(v) for v in weights)
        return cls(joint_state.stamp_ns, roll, pitch, tilt, left, right).to_message()


@dataclass(frozen=True, slots=True)
class TagDetections(Message):
    """/vision/detections: the tags of one camera frame and the soles they place."""

    TITLE = "nao_lab.TagDetections"
    DESCRIPTION = "AprilTag detections in one camera frame and the sole poses derived from them"

    stamp_ns: Annotated[Stamp, {"description": "Capture time of the frame"}]
    frame_id: Annotated[str, {"description": "Camera frame"}] = dataclasses.field(default="camera", kw_only=True)
    mode: Annotated[Literal["full_frame", "tracked"], {"description": "Full-frame search or ROI tracking"}]
    processing_ms: Annotated[float, {"minimum": 0, "description": "Detection time [ms]"}]
    detections: tuple[TagDetection, ...]
    feet: tuple[FootOnFloor, ...]
    #: None: offline tracking, and logs before format 2.
    tick_index: Annotated[int | None, {"minimum": 0, "description": "The control tick that used the frame"}] = None

    @classmethod
    def build(
        cls,
        stamp_ns: int,
        detections: Any,
        feet: Any,
        mode: str,
        processing_ms: float,
        frame_id: str = "camera",
        tick_index: int | None = None,
    ) -> dict[str, Any]:
        """The message of a frame captured at ``stamp_ns`` [ns]: its tags (:meth:`TagDetection.of`)
        and the soles they place (:class:`FootOnFloor`), the detector's mode ("full_frame" or
        "tracked") and time [ms], and the control tick that used it (None: offline tracking)."""
        return cls(stamp_ns, mode, processing_ms, tuple(detections), tuple(feet), tick_index, frame_id=frame_id).to_message()


@dataclass(frozen=True, slots=True)
class GroundTruth(Message):
    """/sim/ground_truth: a simulated robot's true poses, which the controller never sees."""

    TITLE = "nao_lab.GroundTruth"
    DESCRIPTION = "True poses of a simulated robot in the world (never seen by the controller)"

    stamp_ns: Annotated[Stamp, {"description": "Time of the state"}]
    frame_id: Annotated[str, {"description": "World frame"}] = dataclasses.field(default="world", kw_only=True)
    stance: Side
    torso: Annotated[Pose, {"description": "Torso (floating base) pose in the world"}]
    left_sole: Annotated[Pose, {"description": "Left sole pose in the world"}]
    right_sole: Annotated[Pose, {"description": "Right sole pose in the world"}]
    contacts: Contacts | None = None

    @classmethod
    def build(cls, world_state: Any, frame_id: str = "world") -> dict[str, Any]:
        """The message of a :class:`nao_lab.world.WorldState` (its contacts, when a physics
        simulation gives them)."""
        contacts = getattr(world_state, "contacts", None)
        if contacts is not None:
            zmp = contacts.zmp_in_world
            contacts = Contacts(
                Vector3.of(contacts.force_left_n), Vector3.of(contacts.force_right_n), None if zmp is None else Vector3.of([zmp[0], zmp[1], 0.0])
            )
        return cls(
            world_state.stamp_ns,
            world_state.stance,
            Pose.of(world_state.transform_torso_to_world),
            Pose.of(world_state.transform_left_sole_to_world),
            Pose.of(world_state.transform_right_sole_to_world),
            contacts,
            frame_id=frame_id,
        ).to_message()


@dataclass(frozen=True, slots=True)
class RobotCalls(Message):
    """/robot/calls: the robot SDK's calls of one tick (NAOqi) and their latency."""

    TITLE = "nao_lab.RobotCalls"
    DESCRIPTION = "Calls made to the robot's SDK during one tick (NAOqi), with their measured latency"

    stamp_ns: Annotated[Stamp, {"description": "Time of the tick"}]
    calls: tuple[RobotCall, ...]

    @classmethod
    def build(cls, stamp_ns: int, records: Any) -> dict[str, Any]:
        """The message of call records (stamp_ns, method, latency_s, ok)."""
        return cls(stamp_ns, tuple(RobotCall(r.method, r.stamp_ns, r.latency_s * 1e3, r.ok) for r in records)).to_message()


@dataclass(frozen=True, slots=True)
class TrialResult(Message):
    """/trial/result: the run's counters, once at its end (what no per-tick message holds)."""

    TITLE = "nao_lab.TrialResult"
    DESCRIPTION = "The run's counters, recorded once when the trial ends (what no per-tick message holds)"

    stamp_ns: Annotated[Stamp, {"description": "When the trial ended"}]
    ticks: Annotated[int, {"minimum": 0, "description": "Control ticks run"}]
    overruns: Annotated[int, {"minimum": 0}]
    lost_ticks: Annotated[int, {"minimum": 0, "description": "Ticks without a usable estimate"}]
    frames_captured: Annotated[int, {"minimum": 0}]
    frames_processed: Annotated[int, {"minimum": 0}]
    realtime_factor: Annotated[float | None, {"description": "Trial time over wall time (null: not measured)"}]
    camera_ended: bool
    abort_reason: str | None
    abort_message: str | None


#: Every message declared here by its schema's name.
MESSAGES: Mapping[str, type[Message]] = {
    cls.TITLE: cls
    for cls in (
        TagDetections,
        BaseEstimate,
        ControlOutputs,
        ControlError,
        Phase,
        JointTargets,
        JointStates,
        ControlStatus,
        GroundTruth,
        RobotCalls,
        BodySensors,
        TrialResult,
    )
}
for _message in MESSAGES.values():
    _message.object_schema()  # each declaration (and its parts) read at import, not on a trial's first tick
