import cv2
import numpy as np
import pytest

from tpmgen.vision.errors import VisionError, VisionInputError
from tpmgen.vision.frames import CameraFrames, ImageFileFrames, VideoFileFrames, open_frames, read_image


def test_image_files_with_timestamps(tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"f{i}.png"
        cv2.imwrite(str(p), np.full((20, 30, 3), 40 * i, np.uint8))
        paths.append(p)
    frames = list(ImageFileFrames(paths, timestamps_s=[0.0, 0.05, 0.11]))
    assert [f.timestamp_s for f in frames] == [0.0, 0.05, 0.11]
    assert frames[2].image[0, 0, 0] == 80
    assert [f.timestamp_s for f in ImageFileFrames(paths, fps=20)] == [0.0, 0.05, 0.1]
    with pytest.raises(VisionInputError):
        ImageFileFrames(paths, timestamps_s=[0.0])


def test_video_file_timestamps(tmp_path):
    path = tmp_path / "belt.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for i in range(5):
        writer.write(np.full((48, 64, 3), 30 * i, np.uint8))
    writer.release()
    frames = list(open_frames(path))
    assert len(frames) == 5
    np.testing.assert_allclose([f.timestamp_s for f in frames], [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-6)
    assert isinstance(open_frames(path), VideoFileFrames)


def test_missing_sources_are_clear_errors(tmp_path):
    with pytest.raises(VisionInputError, match="nope.png"):
        read_image(tmp_path / "nope.png")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(VisionInputError, match="not a readable image"):
        read_image(tmp_path / "junk.png")
    with pytest.raises(VisionInputError, match="video file not found"):
        VideoFileFrames(tmp_path / "none.avi")
    with pytest.raises(VisionError, match="camera 97"):
        CameraFrames(97)
