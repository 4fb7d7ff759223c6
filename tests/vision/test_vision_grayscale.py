import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.grayscale import eq50_float, to_gray


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)), min_size=1, max_size=64))
@pytest.mark.oracle("eq 50", by="numpy transcription")
def test_eq50_within_one_grey_level(pixels):
    bgr = np.array(pixels, dtype=np.uint8).reshape(1, -1, 3)
    gray = to_gray(bgr).astype(float)
    assert np.max(np.abs(gray - eq50_float(bgr))) <= 1.0


@pytest.mark.oracle("eq 50", by="analytic (pure channels)")
def test_eq50_weights_on_pure_channels():
    # pure red, green, blue in BGR order -> 0.299, 0.587, 0.114 of 255
    bgr = np.array([[[0, 0, 255], [0, 255, 0], [255, 0, 0]]], dtype=np.uint8)
    np.testing.assert_allclose(to_gray(bgr)[0].astype(float), [76.245, 149.685, 29.07], atol=1.0)
    rgb = bgr[..., ::-1]
    np.testing.assert_array_equal(to_gray(rgb, order="rgb"), to_gray(bgr))


def test_grey_passes_through_and_bad_shapes_fail():
    g = np.arange(64, dtype=np.uint8).reshape(8, 8)
    assert to_gray(g) is g
    with pytest.raises(VisionInputError):
        to_gray(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(VisionInputError):
        to_gray(np.zeros((4, 4, 3), np.uint8), order="bgra")


def test_lazy_grey_regions_are_crops_of_the_whole_conversion():
    from tpmgen.vision.grayscale import LazyGray

    rng = np.random.default_rng(3)
    bgr = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    whole = to_gray(bgr)
    lazy = LazyGray(bgr)
    assert lazy.shape == (37, 53)
    np.testing.assert_array_equal(lazy.region(5, 20, 7, 41), whole[5:20, 7:41])
    assert lazy._full is None  # a region did not convert the whole frame
    np.testing.assert_array_equal(lazy.full(), whole)
    np.testing.assert_array_equal(lazy.region(0, 37, 50, 53), whole[:, 50:])
    np.testing.assert_array_equal(LazyGray(bgr[..., ::-1], order="rgb").region(1, 9, 2, 30), whole[1:9, 2:30])
    g = np.arange(64, dtype=np.uint8).reshape(8, 8)
    assert LazyGray(g).full() is g
    with pytest.raises(VisionInputError):
        LazyGray(np.zeros((4, 4, 2), np.uint8))
