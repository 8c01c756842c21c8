"""Foxglove's well-known types in a trial log, encoded as protobuf (log format 3).

The types are the official ones of the ``foxglove-schemas-protobuf`` package: a channel of one
of them carries the type's ``FileDescriptorSet`` as its schema (encoding ``protobuf``, as
``mcap-protobuf-support`` builds it), which Foxglove and Lichtblick read without configuration.
A camera frame is then its JPEG bytes as the encoder made them, where format 2 put them in
JSON as base64 text (a third larger).

The trial's code makes these messages as dicts in Foxglove's field layout, times as ``{sec,
nsec}`` (the builders of :mod:`nao_lab.log.schemas`), and the read model reads the same dicts:
:func:`encode` turns such a dict into the protobuf message's bytes in the writer process, and
:func:`decode` turns the bytes back into the dict, so format 2 and format 3 read alike. Only a
CompressedImage's ``data`` differs: bytes here, base64 text in format 2.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import DecodeError, EncodeError

#: Message encoding of a protobuf channel (MCAP's well-known name).
MESSAGE_ENCODING = "protobuf"
#: Schema encoding of its schema: a serialised ``google.protobuf.FileDescriptorSet``.
SCHEMA_ENCODING = "protobuf"

#: Schema name (the protobuf type's full name) -> its message class, for every Foxglove type a
#: trial log holds.
PROTOBUF_TYPES: Mapping[str, Any] = MappingProxyType({cls.DESCRIPTOR.full_name: cls for cls in (CompressedImage, FrameTransforms, PosesInFrame, Log)})

_TIMESTAMP = "google.protobuf.Timestamp"
_FLOATS = (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT)


def _message_class(schema_name: str) -> Any:
    try:
        return PROTOBUF_TYPES[schema_name]
    except KeyError:
        raise ValueError(f"no protobuf type {schema_name!r} (this version has {', '.join(PROTOBUF_TYPES)})") from None


@functools.cache
def schema_data(schema_name: str) -> bytes:
    """The schema record's data of ``schema_name``: its FileDescriptorSet, serialised."""
    from mcap_protobuf.schema import build_file_descriptor_set

    return build_file_descriptor_set(_message_class(schema_name)).SerializeToString()


def message_fields(schema_data_bytes: bytes, schema_name: str) -> tuple[str, ...]:
    """The field names of message type ``schema_name`` in a serialised FileDescriptorSet
    (empty when the set does not declare it or is not one)."""
    try:
        files = FileDescriptorSet.FromString(schema_data_bytes).file
    except DecodeError:
        return ()
    for file in files:
        for message in file.message_type:
            full_name = f"{file.package}.{message.name}" if file.package else message.name
            if full_name == schema_name:
                return tuple(field.name for field in message.field)
    return ()


def _fill(message: Any, values: Mapping[str, Any], path: str) -> None:
    descriptor = message.DESCRIPTOR
    for name, value in values.items():
        field = descriptor.fields_by_name.get(name)
        if field is None:
            raise ValueError(f"{path}: {descriptor.full_name} has no field {name!r}")
        where = f"{path}.{name}"
        if field.message_type is not None and field.message_type.full_name == _TIMESTAMP:
            stamp = getattr(message, name)
            stamp.seconds, stamp.nanos = int(value["sec"]), int(value["nsec"])
        elif field.message_type is not None:
            if field.is_repeated:
                entries = getattr(message, name)
                for index, entry in enumerate(value):
                    _fill(entries.add(), entry, f"{where}[{index}]")
            else:
                _fill(getattr(message, name), value, where)
        else:
            # NaN and infinity are refused as format 2 refused them (not JSON): a non-finite
            # pose or level is a bug upstream, and Foxglove would draw nothing of it
            if field.type in _FLOATS and any(not math.isfinite(v) for v in (value if field.is_repeated else (value,))):
                raise ValueError(f"{where}: {value!r} is not a finite number")
            if field.is_repeated:
                getattr(message, name).extend(value)
            else:
                setattr(message, name, value)


def encode(schema_name: str, message: Mapping[str, Any]) -> bytes:
    """The protobuf bytes of a message dict in Foxglove's field layout.

    Raises:
        ValueError: An unknown type or field, a non-finite number, or a value of the wrong type.
    """
    proto = _message_class(schema_name)()
    try:
        _fill(proto, message, "$")
        return proto.SerializeToString()
    except (TypeError, KeyError, EncodeError) as error:
        raise ValueError(f"not a {schema_name}: {type(error).__name__}: {error}") from None


def encode_for_channel(message_encoding: str, schema_name: str, message: Mapping[str, Any]) -> bytes:
    """A message's bytes on a channel of ``message_encoding``, as the log writes them and the live
    Foxglove view sends them: protobuf for Foxglove's types, else strict JSON (NaN and Infinity
    are not JSON, and Foxglove and jsonschema refuse them).

    Raises:
        ValueError: Not of the type, or not strict JSON.
        TypeError: A value JSON cannot hold.
    """
    if message_encoding == MESSAGE_ENCODING:
        return encode(schema_name, message)
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode("utf-8")


def compressed_image(stamp_ns: int, image_bytes: bytes, frame_id: str, image_format: str = "jpeg") -> bytes:
    """The protobuf bytes of a foxglove.CompressedImage holding ``image_bytes`` as they are."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    proto = CompressedImage(frame_id=frame_id, data=image_bytes, format=image_format)
    proto.timestamp.seconds, proto.timestamp.nanos = sec, nsec
    return proto.SerializeToString()


def _as_dict(message: Any) -> dict[str, Any]:
    # every field, those at their default too: the dict has the layout of format 2's JSON
    values: dict[str, Any] = {}
    for field in message.DESCRIPTOR.fields:
        value = getattr(message, field.name)
        if field.message_type is not None and field.message_type.full_name == _TIMESTAMP:
            values[field.name] = {"sec": int(value.seconds), "nsec": int(value.nanos)}
        elif field.message_type is not None:
            values[field.name] = [_as_dict(entry) for entry in value] if field.is_repeated else _as_dict(value)
        else:
            values[field.name] = list(value) if field.is_repeated else value
    return values


def decode(schema_name: str, data: bytes) -> dict[str, Any]:
    """The message dict (Foxglove's field layout) of protobuf bytes of type ``schema_name``.

    Raises:
        ValueError: An unknown type, or bytes that are not such a message.
    """
    try:
        return _as_dict(_message_class(schema_name).FromString(data))
    except DecodeError as error:
        raise ValueError(f"not a {schema_name}: {error}") from None
