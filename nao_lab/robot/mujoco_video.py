"""A video of a MuJoCo trial, rendered offscreen after it: the loop only keeps the poses.

During the trial each sample copies the physics robot's configuration (a few microseconds,
at the video's frame rate of trial time); nothing is drawn while the loop runs. After the
trial the poses are replayed into a model of their own and drawn with MuJoCo's offscreen
renderer (EGL on a headless machine), with a camera that follows the torso, into an MP4.
A machine that cannot render says so; the trial and its log are complete either way.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nao_lab.errors import NaoLabError

#: Frames per second of trial time.
VIDEO_FPS = 25.0
#: Frame size [px].
VIDEO_SIZE = (640, 480)


class RenderError(NaoLabError):
    """This machine cannot render the video (no OpenGL context, no MP4 writer)."""


class MujocoVideo:
    """The poses of a MuJoCo robot during a trial, and their video.

    Args:
        robot: The :class:`nao_lab.robot.mujoco_robot.MujocoRobot` of the trial.
        fps: Frames per second of trial time.
    """

    def __init__(self, robot, fps: float = VIDEO_FPS):
        self.robot = robot
        self.fps = float(fps)
        self._poses: list[np.ndarray] = []
        self._next_s = 0.0

    @property
    def frames(self) -> int:
        """Poses kept so far."""
        return len(self._poses)

    def sample(self, t_s: float) -> None:
        """Keep the robot's pose if a frame is due at trial time ``t_s`` [s] (cheap: a copy)."""
        if t_s + 1e-9 >= self._next_s:
            self._poses.append(np.array(self.robot.mj_data.qpos, copy=True))
            self._next_s += 1.0 / self.fps * max(1, int((t_s - self._next_s) * self.fps) + 1)

    def write(self, path: str | Path, size: tuple[int, int] = VIDEO_SIZE) -> Path:
        """Render the kept poses into the MP4 ``path``.

        Raises:
            RenderError: This machine cannot render (the message says why), or no pose was kept.
        """
        if not self._poses:
            raise RenderError("no pose was kept: the trial ended before its first tick")
        # MuJoCo picks its OpenGL backend when it is first imported: a caller that renders sets
        # MUJOCO_GL before that (run-trial --render does); this covers a first import here
        os.environ.setdefault("MUJOCO_GL", "egl")
        import cv2
        import mujoco

        width, height = size
        model = self.robot.mj_model
        data = mujoco.MjData(model)
        try:
            renderer = mujoco.Renderer(model, height, width)
        except Exception as error:
            raise RenderError(f"this machine cannot render offscreen ({type(error).__name__}: {error}); try MUJOCO_GL=egl or osmesa") from None
        camera = mujoco.MjvCamera()
        camera.distance, camera.azimuth, camera.elevation = 1.3, 135.0, -20.0
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (width, height))
        if not writer.isOpened():
            renderer.close()
            raise RenderError(f"OpenCV cannot write an MP4 at {path}")
        try:
            for qpos in self._poses:
                data.qpos[:] = qpos
                mujoco.mj_forward(model, data)
                camera.lookat[:] = (data.qpos[0], data.qpos[1], 0.25)  # follow the torso along its path
                renderer.update_scene(data, camera)
                writer.write(cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
            renderer.close()
        return path
