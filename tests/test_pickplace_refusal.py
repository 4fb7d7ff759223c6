"""Pick-and-place leaves an object that vision refuses on the belt, and logs it."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from tpmgen.pickplace import run as pp_run
from tpmgen.pickplace.cell import CellConfig

SMALL = CellConfig(camera_width_px=640, camera_height_px=360, calibration_views=5, track_frames=4)


@pytest.fixture(scope="module")
def cell():
    return pp_run.build(SMALL, seed=3)


def test_a_refused_object_is_skipped_and_logged(cell, monkeypatch, caplog):
    teach = pp_run._teach
    # taught from an object 7 % larger than the one on the belt: every match is implausible
    monkeypatch.setattr(pp_run, "_teach", lambda c, radius_m, rng: teach(c, min(radius_m * 1.07, 0.065), rng))
    with caplog.at_level(logging.WARNING, logger="tpmgen.pickplace.run"):
        r = pp_run.run_once(cell, 0, np.random.default_rng(5), radius_m=0.05)
    assert r.skipped and not r.success
    assert "vision refused" in r.reason and "implausible" in r.reason and "smaller" in r.reason
    assert not np.isfinite(r.grip_error_m)  # nothing was planned or gripped
    assert any("vision refused" in m for m in caplog.messages)
    out = pp_run.summarize([r], cell.cfg, 0, 0.0)
    assert out["skipped"] == 1 and out["per_run"][0]["skipped"] is True


def test_an_object_with_a_ragged_outline_is_skipped(cell, monkeypatch):
    """A template whose outline was measured as ragged (here: its recorded gap set to 2 px) has an
    uncertain reference point: pick-and-place leaves the object, with the reason."""
    from dataclasses import replace

    teach = pp_run._teach

    def ragged(c, radius_m, rng):
        m = teach(c, radius_m, rng)
        m.features = replace(m.features, outline_gap_px=2.0)
        return m

    monkeypatch.setattr(pp_run, "_teach", ragged)
    r = pp_run.run_once(cell, 0, np.random.default_rng(5), radius_m=0.05)
    assert r.skipped and not r.success
    assert "vision refused" in r.reason and "uncertain" in r.reason and "ragged" in r.reason
