"""Exceptions of nao-lab.

Every error a user can cause derives from :class:`NaoLabError`. Each carries the data that
explains it and says what to do; the CLI prints ``str(error)`` and exits with code 2.
"""

from __future__ import annotations

from pathlib import Path


class NaoLabError(Exception):
    """Base class of every nao-lab error that a user can cause and fix."""


class ConfigError(NaoLabError):
    """A configuration, gait or layout file is missing, malformed or inconsistent.

    Attributes:
        path: The file at fault, if any.
        field: Dotted path of the field at fault, if any.
        reason: What is wrong, without the file and field.
    """

    def __init__(self, message: str, path: str | Path | None = None, field: str | None = None):
        self.path = None if path is None else Path(path)
        self.field = field
        self.reason = message
        where = ""
        if self.path is not None:
            where = f"{self.path}"
            if field:
                where += f", field '{field}'"
            where += ": "
        elif field:
            where = f"field '{field}': "
        super().__init__(where + message)


class UnknownJointError(NaoLabError):
    """A joint name is not one of the NAO's NAOqi joint names.

    Attributes:
        name: The unknown name.
        valid: The valid names.
    """

    def __init__(self, name: str, valid: list[str] | tuple[str, ...]):
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown joint '{name}'; valid NAOqi joint names are: {', '.join(self.valid)}")


class FrameNotFoundError(NaoLabError):
    """A frame name is not in the robot model.

    Attributes:
        name: The missing frame.
        valid: The frames the model has.
    """

    def __init__(self, name: str, valid: list[str] | tuple[str, ...]):
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"frame '{name}' is not in the model; frames: {', '.join(self.valid)}")


class InfeasibleGaitError(NaoLabError):
    """A gait fails a feasibility check (joint limits, ZMP, flat stance, impact invariance)."""


class IKError(NaoLabError):
    """The IK failed to reach its targets within tolerance.

    Attributes:
        residual: Norm of the output error at the last iterate.
        iterations: Iterations spent.
    """

    def __init__(self, residual: float, iterations: int):
        self.residual = residual
        self.iterations = iterations
        super().__init__(f"IK did not converge: residual {residual:.3g} after {iterations} iterations")


class CalibrationError(NaoLabError):
    """A camera calibration is refused or does not fit the data.

    Attributes:
        residual_mm: The measured residual, if the refusal is about accuracy.
        threshold_mm: The allowed residual, if the refusal is about accuracy.
    """

    def __init__(self, message: str, residual_mm: float | None = None, threshold_mm: float | None = None):
        self.residual_mm = residual_mm
        self.threshold_mm = threshold_mm
        super().__init__(message)


class CameraError(NaoLabError):
    """A camera source cannot be opened or stopped delivering frames."""


class RobotConnectionError(NaoLabError):
    """The robot link cannot be established or was lost.

    Attributes:
        url: The robot address.
    """

    def __init__(self, message: str, url: str | None = None):
        self.url = url
        super().__init__(message if url is None else f"{message} (robot at {url})")


class MissingDependencyError(NaoLabError):
    """An optional SDK is not installed.

    Attributes:
        package: The missing import.
        install: The command that installs it.
    """

    def __init__(self, package: str, install: str):
        self.package = package
        self.install = install
        super().__init__(f"the optional package '{package}' is not installed; install it with: {install}")


class RecorderError(NaoLabError):
    """The trial recorder refused a message, or its writer process failed.

    Attributes:
        path: The log file, if known.
        topic: The topic at fault, if any.
    """

    def __init__(self, message: str, path: str | Path | None = None, topic: str | None = None):
        self.path = None if path is None else Path(path)
        self.topic = topic
        where = "" if topic is None else f"topic '{topic}': "
        suffix = "" if self.path is None else f" (log {self.path})"
        super().__init__(where + message + suffix)


class UnknownTopicError(RecorderError):
    """A message was recorded on a topic the trial log does not declare.

    Attributes:
        valid: The declared topics.
    """

    def __init__(self, topic: str, valid: list[str] | tuple[str, ...]):
        self.valid = tuple(valid)
        super().__init__(f"unknown topic; declared topics are: {', '.join(self.valid)}", topic=topic)


class MessageSchemaError(RecorderError):
    """A message does not match the JSON Schema of its topic.

    Attributes:
        schema_name: The schema the message was checked against.
        field: JSON path of the offending field ("$" for the whole message).
    """

    def __init__(self, topic: str, schema_name: str, field: str, detail: str):
        self.schema_name = schema_name
        self.field = field
        super().__init__(f"message does not match schema {schema_name} at {field}: {detail}", topic=topic)


class LogReadError(NaoLabError):
    """A trial log cannot be read (not an MCAP file, or cut before its first record).

    Attributes:
        path: The log file.
    """

    def __init__(self, message: str, path: str | Path):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


class HotJointError(NaoLabError):
    """A joint motor is too hot to start a trial.

    Attributes:
        joint: NAOqi name of the hottest joint.
        state: Its temperature state (1 hot, 2 very hot, 3 critically hot).
        temperature_c: Its temperature [deg C], if known.
    """

    def __init__(self, message: str, joint: str, state: int, temperature_c: float | None = None):
        self.joint = joint
        self.state = state
        self.temperature_c = temperature_c
        super().__init__(message)


class RobotNotReadyError(NaoLabError):
    """The robot may not start a trial as it is (a low battery, the fall manager off); the
    message says what to do."""


class ImageFormatError(NaoLabError, ValueError):
    """An image has the wrong type, dtype or shape for the operation.

    Attributes:
        shape: Shape of the image given, if it is an array.
        dtype: Its dtype, if it is an array.
    """

    def __init__(self, message: str, shape: tuple[int, ...] | None = None, dtype: str | None = None):
        self.shape = shape
        self.dtype = dtype
        super().__init__(message)
