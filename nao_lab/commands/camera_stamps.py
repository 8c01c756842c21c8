"""``--camera-stamps``: how the commands that read an image folder stamp its frames.

One option, one help text, for every command that takes a camera folder.
"""

from __future__ import annotations

import argparse

from nao_lab.vision.file_camera import FOLDER_STAMPS


def add_camera_stamps(parser: argparse.ArgumentParser) -> None:
    """Add ``--camera-stamps auto|names|fps`` (default auto) to ``parser``; its value is
    ``args.camera_stamps``."""
    parser.add_argument(
        "--camera-stamps",
        choices=FOLDER_STAMPS,
        default="auto",
        help="how an image folder's frames are stamped: auto (default): by their file names when every name is an epoch stamp "
        "in nanoseconds (all digits, >= 1e15), else at --fps in name order (0000.png, frame_0001.png, ...); "
        "names: the names are stamps [ns]; fps: at --fps whatever the names",
    )
