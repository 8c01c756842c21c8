"""The vision pipeline of a trial: frames in, both feet's sole poses out (and logged JPEGs).

Two implementations behind one small interface:

- :class:`InlineVision` reads, detects and encodes in the caller's thread. Deterministic,
  for simulated time (`run-trial --fast`, tests) and offline use.
- :class:`ProcessVision` does it all in a worker process, for live trials. A 1080p frame
  costs tens of milliseconds (rendering, for the synthetic camera; a full-frame tag search
  now and then; JPEG encoding): in the control loop's process that would make 50 Hz ticks
  overrun, and a thread would fight the loop for the GIL. The loop only sends a request and
  picks up small results; only JPEGs that are logged cross the process boundary.

For the synthetic camera the request carries the world state to show, and the frame is
stamped with that state's time: its latency is as real as a webcam's exposure-to-host
delay and shows in the frame-to-command numbers.
"""

from __future__ import annotations

import abc
import multiprocessing
import multiprocessing.connection
import os
import time
from dataclasses import dataclass, field
from typing import Any

import cv2

from nao_lab.errors import CameraError
from nao_lab.ipc import enlarge_pipe
from nao_lab.world import WorldStateProvider
from nao_lab.vision.camera import Camera, EndOfStream
from nao_lab.vision.foot_tracker import FootObservation, FootTracker

#: Niceness of the worker process, relative to the trial's.
WORKER_NICENESS = 10
#: How long the first frame may take (worker start, scene set-up) [s].
FIRST_RESULT_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class VisionResult:
    """What the pipeline made of one frame.

    Attributes:
        frame_index: Frame number in its source.
        stamp_ns: Capture (exposure) time [ns].
        observations: Each foot's observation, by side.
        jpeg: The frame as JPEG when it was asked for (for the log), else None.
        processing_ms: Detection and pose time [ms].
        ground_truth: Synthetic frames' ground truth, else None.
    """

    frame_index: int
    stamp_ns: int
    observations: dict[str, FootObservation]
    jpeg: bytes | None = None
    processing_ms: float = 0.0
    ground_truth: Any = field(default=None, repr=False)


class VisionPipeline(abc.ABC):
    """Frames to foot observations. A context manager; ``close()`` is idempotent."""

    @abc.abstractmethod
    def poll(self, want_jpeg: bool) -> VisionResult | None:
        """The newest result not handed out yet (None if there is none); asks for the next frame.

        Raises:
            CameraError: The camera failed.
            EndOfStream: A finite source ended.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Release the camera and the detectors."""

    def __enter__(self) -> "VisionPipeline":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _encode(image, quality: int) -> bytes | None:
    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return buffer.tobytes() if ok else None


class InlineVision(VisionPipeline):
    """Camera and tracker in the caller's thread.

    Args:
        camera: Frame source.
        tracker: Foot tracker calibrated for the camera.
        jpeg_quality: Quality of logged JPEGs.
    """

    def __init__(self, camera: Camera, tracker: FootTracker, jpeg_quality: int = 80):
        self.camera = camera
        self.tracker = tracker
        self.jpeg_quality = jpeg_quality
        self._last_index = -1

    def poll(self, want_jpeg: bool) -> VisionResult | None:  # noqa: D102
        frame = self.camera.read()
        if frame.index == self._last_index:
            return None
        self._last_index = frame.index
        began = time.perf_counter()
        observations = self.tracker.update(frame)
        processing_ms = (time.perf_counter() - began) * 1e3
        jpeg = _encode(frame.image, self.jpeg_quality) if want_jpeg else None
        return VisionResult(frame.index, frame.stamp_ns, observations, jpeg, processing_ms, frame.ground_truth)

    def close(self) -> None:  # noqa: D102
        self.camera.close()
        self.tracker.close()


@dataclass(frozen=True)
class VisionSpec:
    """Everything the worker process needs to build its camera and tracker (picklable).

    Attributes:
        source: "synthetic", or a source for :func:`nao_lab.vision.sources.open_camera`.
        calibration: The floor calibration.
        feet: The feet's tags.
        method: Foot-pose method ("plane" or "floor").
        seed: Seed of the synthetic camera.
        fps: Frame rate of a live device [Hz].
        jpeg_quality: Quality of logged JPEGs.
    """

    source: str
    calibration: Any
    feet: Any
    method: str = "plane"
    seed: int = 0
    fps: float = 30.0
    jpeg_quality: int = 80


def _worker(requests: multiprocessing.connection.Connection, connection: multiprocessing.connection.Connection, spec: VisionSpec) -> None:
    """Serve frame requests until told to stop (runs in the worker process)."""
    from nao_lab.vision.camera import Frame

    # below the control loop: when both want the CPU, the loop's wake-up comes first
    try:
        os.nice(WORKER_NICENESS)
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= 2:  # keep the first core free for the control loop
            os.sched_setaffinity(0, {cpus[-1]})
    except (OSError, AttributeError):
        pass
    camera = None
    tracker = None
    try:
        if spec.source == "synthetic":
            from nao_lab.vision.synthetic_camera import SyntheticCamera

            camera = SyntheticCamera(world=None, feet=spec.feet, seed=spec.seed)  # states come with requests
        else:
            from nao_lab.vision.sources import open_camera

            camera = open_camera(spec.source, fps=spec.fps)
        tracker = FootTracker(spec.calibration, spec.feet, method=spec.method)
        connection.send(("ready",))
        last_index = -1
        while True:
            request = requests.recv()
            if request is None:
                break
            index, state, want_jpeg = request
            if state is not None:
                image, truth = camera.render(state, index)
                frame = Frame(image=image, stamp_ns=int(state.stamp_ns), index=index, ground_truth=truth)
            else:
                frame = camera.read()
                if frame.index == last_index:
                    connection.send(("none",))
                    continue
            last_index = frame.index
            began = time.perf_counter()
            observations = tracker.update(frame)
            processing_ms = (time.perf_counter() - began) * 1e3
            jpeg = _encode(frame.image, spec.jpeg_quality) if want_jpeg else None
            connection.send(("result", VisionResult(frame.index, frame.stamp_ns, observations, jpeg, processing_ms, frame.ground_truth)))
    except EndOfStream:
        _send(connection, ("end",))
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception as error:  # reported to the loop, which turns it into a camera fault
        _send(connection, ("error", f"{type(error).__name__}: {error}"))
    finally:
        for part in (tracker, camera):
            if part is not None:
                part.close()


def _send(connection: multiprocessing.connection.Connection, message: tuple) -> None:
    try:
        connection.send(message)
    except OSError:
        pass


class ProcessVision(VisionPipeline):
    """Camera, detection and JPEG encoding in a worker process.

    Args:
        spec: How to build the camera and tracker.
        world: The world to show, for the synthetic camera (None for real cameras).
    """

    def __init__(self, spec: VisionSpec, world: WorldStateProvider | None = None):
        if spec.source == "synthetic" and world is None:
            raise CameraError("the synthetic camera needs a world to show (a simulated robot)")
        self.spec = spec
        self.world = world
        context = multiprocessing.get_context("spawn")
        # two one-way pipes (a duplex Pipe is a socket): the results pipe is enlarged so a
        # result with its JPEG arrives in one write, never half-sent while a tick waits
        request_receiver, self._requests = context.Pipe(duplex=False)
        self._connection, result_sender = context.Pipe(duplex=False)
        enlarge_pipe(result_sender.fileno())
        self._process = context.Process(target=_worker, args=(request_receiver, result_sender, spec), name="nao-lab-vision", daemon=True)
        self._process.start()
        request_receiver.close()
        result_sender.close()
        self._closed = False
        self._in_flight = False
        self._next_index = 0
        self._started = False
        reply = self._receive(FIRST_RESULT_TIMEOUT_S)
        if reply[0] != "ready":
            self.close()
            self._raise(reply)

    def poll(self, want_jpeg: bool) -> VisionResult | None:  # noqa: D102
        if self._closed:
            raise CameraError("the vision pipeline is closed")
        result = None
        if self._in_flight and (not self._started or self._connection.poll()):
            reply = self._receive(FIRST_RESULT_TIMEOUT_S if not self._started else 5.0)
            self._in_flight = False
            self._started = True
            if reply[0] == "result":
                result = reply[1]
            elif reply[0] != "none":
                self._raise(reply)
        if not self._in_flight:
            state = self.world.world_state() if self.world is not None else None
            self._requests.send((self._next_index, state, want_jpeg))
            self._next_index += 1
            self._in_flight = True
        return result

    def close(self) -> None:  # noqa: D102
        if self._closed:
            return
        self._closed = True
        _send(self._requests, None)
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=2.0)
        self._requests.close()
        self._connection.close()

    def _receive(self, timeout_s: float) -> tuple:
        try:
            if not self._connection.poll(timeout_s):
                raise CameraError(f"the camera delivered nothing for {timeout_s:.0f} s")
            return self._connection.recv()
        except (EOFError, OSError):
            raise CameraError("the vision process died") from None

    @staticmethod
    def _raise(reply: tuple) -> None:
        if reply[0] == "end":
            raise EndOfStream()
        raise CameraError(f"camera failed: {reply[1] if len(reply) > 1 else reply}")
