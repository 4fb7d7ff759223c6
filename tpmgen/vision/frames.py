"""Frames with capture timestamps, from a camera, a video file or image files.

Timestamps are seconds. A camera's frames are stamped with the host's monotonic clock
when the grab returns; a video's with its container's position (CAP_PROP_POS_MSEC), or
index / fps when the container has none; image files with explicit times, index / fps, or
else the files' modification times.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from tpmgen.vision.errors import VisionError, VisionInputError

VIDEO_EXTENSIONS = {".avi", ".mp4", ".mkv", ".mov", ".webm", ".m4v", ".mpg", ".mpeg"}


@dataclass
class Frame:
    """One image (BGR uint8 as OpenCV delivers it, or grey) and when it was captured."""

    image: np.ndarray = field(repr=False)
    timestamp_s: float
    index: int = 0
    source: str = ""


class CameraFrames:
    """Frames from a camera by index (``cv2.VideoCapture(index)``), e.g. a Logitech C920."""

    def __init__(self, index: int, width: int | None = None, height: int | None = None, fps: float | None = None,
                 clock=time.monotonic):
        self.index = int(index)
        self.clock = clock
        self.cap = cv2.VideoCapture(self.index)
        if not self.cap.isOpened():
            raise VisionError(f"camera {self.index}: cannot be opened (not connected, or in use)")
        if width:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
        if height:
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        if fps:
            self.cap.set(cv2.CAP_PROP_FPS, float(fps))
        self._n = 0

    def read(self) -> Frame:
        ok, image = self.cap.read()
        t = self.clock()
        if not ok or image is None:
            raise VisionError(f"camera {self.index}: no frame delivered")
        self._n += 1
        return Frame(image, float(t), self._n - 1, f"camera {self.index}")

    def __iter__(self):
        while True:
            yield self.read()

    def close(self) -> None:
        self.cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class VideoFileFrames:
    """Frames of a video file, stamped with the container's timestamps."""

    def __init__(self, path):
        self.path = os.fspath(path)
        if not os.path.exists(self.path):
            raise VisionInputError(f"{self.path}: video file not found")
        self.cap = cv2.VideoCapture(self.path)
        if not self.cap.isOpened():
            raise VisionInputError(f"{self.path}: not a readable video")
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)

    def __iter__(self):
        index = 0
        last = -1.0
        while True:
            ok, image = self.cap.read()
            if not ok or image is None:
                break
            t = float(self.cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0) / 1e3
            if t <= last:  # container without usable timestamps
                if self.fps <= 0:
                    raise VisionInputError(f"{self.path}: video has neither timestamps nor a frame rate")
                t = index / self.fps
            last = t
            yield Frame(image, t, index, self.path)
            index += 1
        self.cap.release()


class ImageFileFrames:
    """Frames from image files (in the order given)."""

    def __init__(self, paths, timestamps_s=None, fps: float | None = None):
        self.paths = [os.fspath(p) for p in paths]
        if not self.paths:
            raise VisionInputError("no image files given")
        if timestamps_s is not None and len(timestamps_s) != len(self.paths):
            raise VisionInputError(f"{len(timestamps_s)} timestamps for {len(self.paths)} images")
        if fps is not None and not fps > 0:
            raise VisionInputError(f"fps must be positive, got {fps}")
        self.timestamps_s = None if timestamps_s is None else [float(t) for t in timestamps_s]
        self.fps = fps

    def __iter__(self):
        for i, path in enumerate(self.paths):
            image = read_image(path)
            if self.timestamps_s is not None:
                t = self.timestamps_s[i]
            elif self.fps:
                t = i / self.fps
            else:
                t = os.stat(path).st_mtime
            yield Frame(image, t, i, path)


def read_image(path) -> np.ndarray:
    """Reads an image file as OpenCV does (BGR), with an error that names the file."""
    from tpmgen.inputs import read_image_file

    return read_image_file(path, error=VisionInputError)      # size- and header-checked


def open_frames(source, **kwargs):
    """A frame source: an int (or digit string) is a camera index, a video file by its
    extension, else one or more image files."""
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit()):
        return CameraFrames(int(source), **kwargs)
    if isinstance(source, (str, os.PathLike)):
        if os.path.splitext(os.fspath(source))[1].lower() in VIDEO_EXTENSIONS:
            return VideoFileFrames(source)
        return ImageFileFrames([source], **kwargs)
    return ImageFileFrames(list(source), **kwargs)
