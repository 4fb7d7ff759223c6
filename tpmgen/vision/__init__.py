"""Host vision for tpmgen: frames, eq 50 grayscale, calibration, template matching (eq 52),
conveyor tracking and synthetic scenes with exact ground truth.

The public names below are imported lazily, so that importing ``tpmgen.vision.commands``
(for the command line) does not load OpenCV.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Camera": "camera", "default_camera": "camera",
    "to_gray": "grayscale",
    "Frame": "frames", "CameraFrames": "frames", "VideoFileFrames": "frames", "ImageFileFrames": "frames",
    "open_frames": "frames", "read_image": "frames",
    "Scene": "scene", "Hexagon": "scene", "Belt": "scene", "render_scene": "scene", "conveyor_scene": "scene",
    "Lighting": "render", "Sensor": "render",
    "DotGrid": "dotgrid", "render_calibration_views": "dotgrid", "GridFrame": "dotgrid", "grid_frame": "dotgrid",
    "Calibration": "calibration", "calibrate": "calibration", "find_dot_grid": "calibration",
    "Template": "template",
    "Matcher": "matching", "Detection": "matching", "Prediction": "matching",
    "Tracker": "tracking",
    "SimulatedCell": "repeatability", "build_cell": "repeatability", "run_repeatability": "repeatability",
    "VisionError": "errors", "VisionInputError": "errors", "GridNotFoundError": "errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tpmgen.vision' has no attribute {name!r}")
    return getattr(importlib.import_module(f"tpmgen.vision.{module}"), name)
