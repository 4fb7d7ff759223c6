"""Templates and locating on objects that break a simple segmentation (printed cards, labels,
highlights, textured, striped and dark belts, darker objects, texture-only objects, an ROI
that cuts the object, uneven light), on rendered scenes with exact ground truth, and the
matcher's refusal of ambiguous and implausible matches."""

import json
import math

import cv2
import numpy as np
import pytest

from tpmgen.cli import main
from tpmgen.vision import template as template_module
from tpmgen.vision.cards import Card, Placed
from tpmgen.vision.errors import VisionInputError
from tpmgen.vision.matching import Matcher
from tpmgen.vision.regression import SCENE_CLASSES, TARGETS, render, run_class, teach
from tpmgen.vision.space import PlaneSpace
from tpmgen.vision.template import Template


def _ref_error_m(cell, taught):
    """Template reference on the calibrated plane vs the truth (grid frame), metres."""
    space = PlaneSpace(cell.calibration.camera, taught.placed.obj.height_m)
    xm, ym = space.template_reference_m(taught.template)
    xt, yt = cell.frame.from_belt(*taught.reference_belt_m)
    return math.hypot(xm - xt, ym - yt)


@pytest.mark.parametrize("name", ["photo-card", "label", "darker-than-belt", "dark-belt", "glossy"])
def test_object_template_is_the_whole_object(cell, name):
    """A print's bright region is not taken for the object: the object is the whole card, and
    its reference point is the card's area centroid on the plane (truth: the card's centre)."""
    taught = teach(cell, SCENE_CLASSES[name], np.random.default_rng(7))
    f = taught.template.features
    assert f.kind == "object", f.reason
    assert "ring around it looks like the border" in f.reason
    assert _ref_error_m(cell, taught) < 0.05e-3


@pytest.mark.parametrize("name", ["cut-by-roi", "photo-bleed"])
def test_patch_reference_is_the_plane_point_of_the_roi_centre(cell, name):
    """An object cut by the ROI, or whose outline is not closed, is a patch; its reference on the
    plane is the point the ROI centre shows (truth from the true camera, not the calibration)."""
    taught = teach(cell, SCENE_CLASSES[name], np.random.default_rng(7))
    f = taught.template.features
    assert f.kind == "patch" and "because" in f.reason
    h, w = taught.template.image.shape
    assert f.reference_px == ((w - 1) / 2.0, (h - 1) / 2.0)
    assert _ref_error_m(cell, taught) < 0.05e-3


def test_kind_can_be_chosen(cell):
    taught = teach(cell, SCENE_CLASSES["photo-card"], np.random.default_rng(7))
    tpl = taught.template
    image = render(cell, SCENE_CLASSES["photo-card"], taught.placed, np.random.default_rng(8))
    patch = Template.from_image(image, tpl.roi, kind="patch")
    assert patch.features.kind == "patch" and "asked for" in patch.features.reason
    with pytest.raises(VisionInputError, match="no object in the template.*--kind patch"):
        x, y, w, h = tpl.roi
        Template.from_image(image, (x + 40, y + 30, w - 80, h - 60), kind="object")  # inside the print
    with pytest.raises(VisionInputError, match="kind must be one of"):
        Template.from_image(image, tpl.roi, kind="blob")


def test_locate_never_re_derives_the_template(cell, tmp_path, monkeypatch):
    """The kind, support and reference come from the template file: building a matcher from a
    loaded template runs no segmentation, and the reference maps to the same plane point."""
    taught = teach(cell, SCENE_CLASSES["label"], np.random.default_rng(7))
    taught.template.record_plane_view(cell.calibration, taught.placed.obj.height_m)
    taught.template.save(tmp_path / "label.template")
    back = Template.load(tmp_path / "label.template")
    assert back.features.kind == "object" and back.features.coverage is not None
    assert back.plane_view["reference_m"] == pytest.approx(taught.template.plane_view["reference_m"], abs=1e-9)

    def refuse(*a, **k):
        raise AssertionError("locate re-derived the template")

    monkeypatch.setattr(template_module, "analyze", refuse)
    monkeypatch.setattr(template_module, "segment", refuse)
    matcher = Matcher(back, cell.calibration, height_m=taught.placed.obj.height_m)
    assert matcher.features.kind == "object"
    assert matcher.space.template_mapping["reference_m"] == pytest.approx(back.plane_view["reference_m"], abs=1e-6)


# Scene classes located within the targets (2 random poses each, one empty frame; the 8-pose
# figures on other seeds and variants are in docs/vision.md, "Regression scenes").
MET = ["photo-card", "label", "glossy", "striped-belt", "photo-bleed", "dark-belt", "darker-than-belt",
       "cut-by-roi", "uneven-light"]


@pytest.mark.parametrize("name", MET)
def test_regression_scene_targets(cell, name):
    res = run_class(cell, name, 2, np.random.default_rng(7))
    assert res["kind"] == SCENE_CLASSES[name].expect_kind, res["kind_reason"]
    assert res["found"] == res["trials"], res["per_trial"]
    assert res["empty_false_finds"] == 0
    assert res["max_err_xy_m"] <= TARGETS["max_err_xy_m"], res["per_trial"]
    assert res["max_err_angle_deg"] <= TARGETS["max_err_angle_deg"], res["per_trial"]


def test_ragged_outline_is_refused(cell):
    """A checker about the belt's grey: its outline is notched wherever a light square meets the
    belt, its centroid is off by about 0.5 mm, so every match is refused (never reported)."""
    res = run_class(cell, "same-grey-texture", 1, np.random.default_rng(7))
    assert res["kind"] == "object" and "ragged" in res["kind_reason"]
    assert res["found"] == 0 and res["refused"] == 1 and res["empty_false_finds"] == 0
    row = res["per_trial"][0]
    assert row["quality"] == "uncertain" and "ragged" in row["reason"]


def test_two_alike_objects_are_ambiguous(cell):
    """locate never picks one of two equally good matches: it refuses, naming the second."""
    sc = SCENE_CLASSES["label"]
    taught = teach(cell, sc, np.random.default_rng(7))
    a, b = sc.make(-0.08, 0.0, 30.0).obj, sc.make(0.08, 0.01, 120.0).obj
    from tpmgen.vision.scene import Scene, render_scene

    scene = Scene(objects=(), belt=sc.belt, lighting=sc.lighting)
    frame = render_scene(cell.camera, scene, 0.0, np.random.default_rng(9),
                         extra_surfaces=[Placed(a).surface(), Placed(b).surface()])
    det = taught.matcher.locate(frame)
    assert not det.found and det.quality == "ambiguous" and "second match" in det.reason
    assert det.second_score is not None and det.second_score >= det.score - 0.05
    assert len(taught.matcher.locate_all(frame)) == 2


@pytest.mark.parametrize("scale", [0.95, 1.05])
def test_wrong_scale_is_implausible(cell, scale):
    """A match whose size does not fit the calibration (here: a plate 5 % smaller or larger
    than the taught one, as another object or a wrong object height would look) is refused,
    with the scale it measured; the taught plate itself measures 1."""
    sc = SCENE_CLASSES["darker-than-belt"]
    taught = teach(cell, sc, np.random.default_rng(7))
    card = sc.make(0.03, -0.02, 40.0).obj
    other = Placed(Card(card.x_m, card.y_m, card.angle_deg, card.width_m * scale, card.length_m * scale,
                        face=card.face))
    det = taught.matcher.locate(render(cell, sc, other, np.random.default_rng(10)))
    assert not det.found and det.quality == "implausible", (det.quality, det.score, det.scale)
    assert abs(det.scale - scale) < 0.01
    assert ("larger" if scale > 1 else "smaller") in det.reason
    right = taught.matcher.locate(render(cell, sc, Placed(card), np.random.default_rng(10)))
    assert right.found and right.quality == "ok" and abs(right.scale - 1.0) < 0.005


def test_cli_template_kind_and_refusal(cell, tmp_path, capsys):
    sc = SCENE_CLASSES["label"]
    taught = teach(cell, sc, np.random.default_rng(7))
    rng = np.random.default_rng(11)
    cv2.imwrite(str(tmp_path / "teach.png"), render(cell, sc, taught.placed, rng))
    a, b = sc.make(-0.08, 0.0, 30.0).obj, sc.make(0.08, 0.01, 120.0).obj
    from tpmgen.vision.scene import Scene, render_scene

    two = render_scene(cell.camera, Scene(objects=(), belt=sc.belt), 0.0, rng,
                       extra_surfaces=[Placed(a).surface(), Placed(b).surface()])
    cv2.imwrite(str(tmp_path / "two.png"), two)
    cv2.imwrite(str(tmp_path / "one.png"), render(cell, sc, sc.make(0.05, -0.03, 77.0), rng))
    cell.calibration.save(str(tmp_path / "cal.json"))
    roi = ",".join(str(v) for v in taught.template.roi)
    h_mm = str(taught.placed.obj.height_m * 1e3)
    rc = main(["vision", "template", str(tmp_path / "teach.png"), "--roi", roi, "--out", str(tmp_path / "t"),
               "--calib", str(tmp_path / "cal.json"), "--height-mm", h_mm, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["kind"] == "object" and out["kind_reason"] and "plane_view" in out
    rc = main(["vision", "locate", str(tmp_path / "one.png"), "--calib", str(tmp_path / "cal.json"),
               "--template", str(tmp_path / "t"), "--height-mm", h_mm, "--json"])
    det = json.loads(capsys.readouterr().out)
    assert rc == 0 and det["found"] and det["quality"] == "ok" and det["template_kind"] == "object"
    assert det["reference_m"] == pytest.approx(det["recorded_reference_m"], abs=1e-9)
    rc = main(["vision", "locate", str(tmp_path / "two.png"), "--calib", str(tmp_path / "cal.json"),
               "--template", str(tmp_path / "t"), "--height-mm", h_mm, "--json"])
    cap = capsys.readouterr()
    det = json.loads(cap.out)
    assert rc == 1 and not det["found"] and det["quality"] == "ambiguous"
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and "refused" in lines[0] and "ambiguous" in lines[0]
    rc = main(["vision", "template", str(tmp_path / "teach.png"), "--roi", roi, "--kind", "patch",
               "--out", str(tmp_path / "p"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["kind"] == "patch"
