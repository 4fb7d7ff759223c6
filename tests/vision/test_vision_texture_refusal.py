"""A texture-only object with a ragged outline is refused by what its template says, before any
sweep: a refused object costs a full search no coarse-sweep work (its sweep would run at pyramid
level 1 over 200+ rotations), and the refusal keeps its reason."""

from dataclasses import replace

import numpy as np
import pytest

from tpmgen.vision.regression import SCENE_CLASSES, render, teach


@pytest.fixture(scope="module")
def taught(cell):
    return teach(cell, SCENE_CLASSES["same-grey-texture"], np.random.default_rng(7))


def test_texture_only_object_is_refused_without_a_sweep(cell, taught):
    m = taught.matcher
    assert m.features.ragged and m.features.polarity == 0 and m.top == 1
    sc = taught.sc
    frame = render(cell, sc, sc.make(0.01, 0.0, 33.0), np.random.default_rng(3))
    det = m.locate(frame)
    assert not det.found and det.quality == "uncertain" and "ragged" in det.reason
    assert det.x_m is None and det.mode == "full"  # no position is reported
    assert m.sweep.evaluations == 0
    assert m.sweep._cached_bytes == 0  # nor are the rotations' spectra made for it
    # the same frame with the outline taken as clean sweeps every rotation (the counter counts)
    ragged = m.features
    m.features = replace(ragged, outline_gap_px=0.0)
    try:
        m.locate(frame)
    finally:
        m.features = ragged
    assert m.sweep.evaluations >= len(m.angles) > 200
