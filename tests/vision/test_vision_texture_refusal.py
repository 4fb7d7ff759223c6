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
    # locate_all sweeps (no time target) but reports no match of it as found
    dets = m.locate_all(frame)
    assert dets and all(not d.found and d.quality == "uncertain" and "ragged" in d.reason for d in dets)


def test_cli_locate_refuses_the_texture_only_object(cell, taught, tmp_path, capsys):
    """`vision locate` on the texture-only object: exit 1, the refusal in the JSON and one line
    on stderr, no position."""
    import json

    import cv2

    from tpmgen.cli import main

    sc = taught.sc
    taught.template.save(tmp_path / "t")
    cell.calibration.save(str(tmp_path / "cal.json"))
    cv2.imwrite(str(tmp_path / "one.png"), render(cell, sc, sc.make(-0.03, 0.02, 71.0), np.random.default_rng(4)))
    rc = main(["vision", "locate", str(tmp_path / "one.png"), "--calib", str(tmp_path / "cal.json"),
               "--template", str(tmp_path / "t"), "--height-mm", str(taught.placed.obj.height_m * 1e3), "--json"])
    cap = capsys.readouterr()
    det = json.loads(cap.out)
    assert rc == 1 and not det["found"] and det["quality"] == "uncertain" and "ragged" in det["reason"]
    assert det["x_m"] is None and det["template_kind"] == "object"
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and "refused" in lines[0] and "uncertain" in lines[0]
