"""The full search's coarse sweep by the DFT (``tpmgen.vision.sweep``): eq 52 as
``cv2.matchTemplate`` (TM_CCOEFF_NORMED) computes it, the same coarse candidates in the
matcher, and a second peak near the first still found at the coarse level (ambiguity)."""

import math

import cv2
import numpy as np
import pytest
from skimage import data

from tpmgen.vision.matching import Matcher
from tpmgen.vision.sweep import SpectralSweep
from tpmgen.vision.template import Template


def _rotations(image, n, size):
    h, w = image.shape
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    out = []
    for k in range(n):
        m = cv2.getRotationMatrix2D(c, 360.0 * k / n, 1.0)
        m[:, 2] += ((size - 1) / 2.0 - c[0], (size - 1) / 2.0 - c[1])
        out.append(cv2.warpAffine(image, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))
    return out


def test_scores_are_opencvs_ccoeff_normed():
    """Textured image with a flat strip (no correlation there: 0) and a border of replicated
    rows; templates of a photograph at several rotations. A flat template (which
    ``Template.from_image`` refuses) scores 0 everywhere, where OpenCV gives 1."""
    photo = data.camera().astype(np.float32)
    image = cv2.resize(photo, (175, 104), interpolation=cv2.INTER_AREA)
    image[:, 120:160] = 77.0  # a flat strip, wider than the templates
    image[-8:] = image[-9]  # replicated rows, as a plane view's border is
    templates = _rotations(cv2.resize(photo[60:260, 180:380], (25, 25), interpolation=cv2.INTER_AREA), 7, 25)
    templates.append(np.full((25, 25), 130.0, np.float32))
    sweep = SpectralSweep(templates)
    ks = [6, 0, 3, 7]
    got = sweep.scores(image, ks)
    for i, k in enumerate(ks[:3]):
        want = cv2.matchTemplate(image, templates[k].astype(np.float32), cv2.TM_CCOEFF_NORMED)
        np.testing.assert_allclose(got[i], np.nan_to_num(want, nan=0.0), atol=1e-4, rtol=0)
    assert np.all(got[:, :, 121:135] == 0.0)  # windows wholly inside the flat strip
    assert np.all(got[3] == 0.0)  # the flat template
    # a template cut from the image scores 1 where it was cut
    cut = SpectralSweep([image[30:55, 40:65]]).scores(image, [0])[0]
    assert np.unravel_index(np.argmax(cut), cut.shape) == (30, 40) and cut[30, 40] > 0.9999


def test_spectra_beyond_the_cache_budget_are_computed_when_used():
    rng = np.random.default_rng(3)
    image = rng.normal(100, 20, (60, 90)).astype(np.float32)
    templates = [rng.normal(100, 20, (11, 11)).astype(np.float32) for _ in range(4)]
    kept = SpectralSweep(templates)
    tight = SpectralSweep(templates, cache_bytes=0)
    tight.prepare(image.shape)
    np.testing.assert_array_equal(kept.scores(image, range(4)), tight.scores(image, range(4)))
    assert tight._cached_bytes == 0 and kept._cached_bytes > 0


def _two_copies(photo, roi, gap_px, angle2_deg=0.0, canvas=(480, 640)):
    """The ROI's content pasted twice on a light-noise canvas, the second rotated, ``gap_px``
    apart (centre to centre, along u)."""
    x, y, w, h = roi
    patch = photo[y:y + h, x:x + w].astype(np.float32)
    rng = np.random.default_rng(5)
    out = rng.normal(128.0, 6.0, canvas).astype(np.float32)
    cu, cv = canvas[1] / 2.0 - gap_px / 2.0, canvas[0] / 2.0
    centres = [(cu, cv), (cu + gap_px, cv)]
    yy, xx = np.mgrid[0:canvas[0], 0:canvas[1]]
    for (u, v), a in zip(centres, (0.0, angle2_deg)):
        m = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), -a, 1.0)
        m[:, 2] += (u - (w - 1) / 2.0, v - (h - 1) / 2.0)
        warped = cv2.warpAffine(patch, m, (canvas[1], canvas[0]), flags=cv2.INTER_CUBIC)
        disc = (xx - u) ** 2 + (yy - v) ** 2 <= (0.5 * min(w, h) - 2) ** 2
        out[disc] = warped[disc]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8), centres


def _same_peaks(fast, slow):
    """The same coarse candidates: count, order, place (to 1e-3 px) and angle index."""
    assert len(fast) == len(slow), (fast, slow)
    np.testing.assert_allclose([(p.x, p.y) for p in fast], [(p.x, p.y) for p in slow], atol=1e-3)
    assert [p.angle for p in fast] == [p.angle for p in slow]


@pytest.fixture(scope="module")
def photo_template():
    photo = data.camera()
    roi = (200, 70, 110, 110)
    return photo, roi, Template.from_image(photo, roi, kind="patch")


@pytest.mark.parametrize("angle2_deg", [0.0, 90.0])
def test_a_second_copy_next_to_the_first_is_a_coarse_peak_and_ambiguous(photo_template, angle2_deg):
    """Two copies of the patch side by side (their discs 4 px apart), the second upright or
    turned: the sweep at the top level proposes both, the DFT's candidates are those of
    cv2.matchTemplate, and locate refuses the match as ambiguous."""
    photo, roi, tpl = photo_template
    m = Matcher(tpl, image_size=(640, 480))
    gap = 2 * (0.5 * min(roi[2:]) - 2) + 4
    frame, centres = _two_copies(photo, roi, gap, angle2_deg)
    image_l = m.space.coarse(frame, m.top)
    n = len(m.angles)
    fast = m._coarse_peaks(image_l, range(n), m.max_candidates, alternatives=True, spectral=True)
    slow = m._coarse_peaks(image_l, range(n), m.max_candidates, alternatives=True, spectral=False)
    _same_peaks(fast, slow)
    f = 1 << m.top
    for u, v in centres:  # each copy has a coarse candidate within a coarse pixel
        assert min(math.hypot(p.x - u, p.y - v) for p in fast) < 1.5 * f, (u, v, fast)
    det = m.locate(frame)
    assert not det.found and det.quality == "ambiguous", (det.quality, det.score, det.second_score)
    assert det.second_score >= det.score - 0.05


def test_a_near_symmetric_print_proposes_the_other_angle(photo_template):
    """A patch that is its own 180 deg rotation but for a faint mark: the best coarse peak's
    angle profile has a second maximum 180 deg away, the sweep proposes it at the same place,
    and the full search refuses the match as ambiguous (the angle is not known)."""
    photo, roi, _ = photo_template
    x, y, w, h = roi
    patch = photo[y:y + h, x:x + w].astype(np.float32)
    sym = 0.5 * (patch + patch[::-1, ::-1])
    sym[20:26, 30:40] += 6.0  # the faint mark that breaks the symmetry
    canvas = np.random.default_rng(8).normal(128.0, 6.0, (480, 640)).astype(np.float32)
    canvas[200:200 + h, 260:260 + w] = sym
    frame = np.clip(np.rint(canvas), 0, 255).astype(np.uint8)
    tpl = Template.from_image(frame, (260, 200, w, h), kind="patch", symmetry=1)
    m = Matcher(tpl, image_size=(640, 480))
    image_l = m.space.coarse(frame, m.top)
    peaks = m._coarse_peaks(image_l, range(len(m.angles)), m.max_candidates, alternatives=True, spectral=True)
    best = peaks[0]
    turned = [p for p in peaks[1:] if math.hypot(p.x - best.x, p.y - best.y) < 1e-9
              and abs((p.angle - best.angle) % (2 * math.pi) - math.pi) < math.radians(10)]
    assert turned, peaks
    det = m.locate(frame)
    assert not det.found and det.quality == "ambiguous", (det.quality, det.score, det.second_score)


def test_two_labels_side_by_side_are_ambiguous(cell):
    """Two alike labels 3 mm apart, long sides facing (centres 53 mm apart, the template's
    radius is about 50 mm on the plane): the sweep finds both at the top level, with the same
    candidates as cv2.matchTemplate's maps give, and locate refuses the match as ambiguous."""
    from tpmgen.vision.cards import Placed
    from tpmgen.vision.grayscale import LazyGray
    from tpmgen.vision.regression import SCENE_CLASSES, teach
    from tpmgen.vision.scene import Scene, render_scene

    sc = SCENE_CLASSES["label"]
    taught = teach(cell, sc, np.random.default_rng(7))
    m = taught.matcher
    a, b = sc.make(0.02, -0.0365, 0.0).obj, sc.make(0.02, 0.0165, 0.0).obj
    frame = render_scene(cell.camera, Scene(objects=(), belt=sc.belt, lighting=sc.lighting), 0.0,
                         np.random.default_rng(9), extra_surfaces=[Placed(a).surface(), Placed(b).surface()])
    image_l = m.space.coarse(LazyGray(frame), m.top)
    n = len(m.angles)
    fast = m._coarse_peaks(image_l, range(n), m.max_candidates, alternatives=True, spectral=True)
    slow = m._coarse_peaks(image_l, range(n), m.max_candidates, alternatives=True, spectral=False)
    _same_peaks(fast, slow)
    f = 1 << m.top
    for card in (a, b):
        xm, ym, _ = taught.truth(cell, card)
        u, v = m.space.from_world(xm, ym)
        assert min(math.hypot(p.x - u, p.y - v) for p in fast) < 1.5 * f, (u, v, fast)
    det = m.locate(frame)
    assert not det.found and det.quality == "ambiguous", (det.quality, det.score, det.second_score)


def test_locate_polishes_only_the_candidates_near_the_best(cell):
    """locate gives the robust polish only to candidates within POLISH_MARGIN of the best eq 52
    score: those are exactly the polish-all candidates, the others exactly the unpolished ones
    (they can be neither the best nor ambiguous), and the reported match is the same. A polish
    that lowered a near candidate's score by more than the guard makes it polish them all."""
    from tpmgen.vision import matching as M
    from tpmgen.vision.grayscale import LazyGray
    from tpmgen.vision.regression import SCENE_CLASSES, render, teach

    sc = SCENE_CLASSES["label"]
    rng = np.random.default_rng(7)
    taught = teach(cell, sc, rng)
    m = taught.matcher
    frame = render(cell, sc, sc.make(-0.05, 0.03, 200.0), rng)
    g = LazyGray(frame)
    every = m._refined_candidates(g, m.max_candidates, polish_all=True)
    near = m._refined_candidates(g, m.max_candidates, polish_all=False)
    assert len(every) == len(near) >= 2
    top = max(c.score for c in near)
    skipped = 0
    for a, b in zip(every, near):
        if b.score >= top - M.POLISH_MARGIN:
            assert (a.x, a.y, a.angle, a.score) == (b.x, b.y, b.angle, b.score)
        else:
            skipped += 1
            assert b.score < max(c.score for c in every) - M.AMBIGUITY_MARGIN
    assert skipped >= 1
    d_all = M.Matcher._checked(m, m._edge_refined(max(every, key=lambda c: c.score), g), "full", None, g,
                               m._second(max(every, key=lambda c: c.score), every))
    d = m.locate(frame)
    assert (d.found, d.quality, d.x_m, d.y_m, d.angle_deg, d.score) == (
        d_all.found, d_all.quality, d_all.x_m, d_all.y_m, d_all.angle_deg, d_all.score)
    # the guard: a polish that lowers every score by 0.2 is applied to all candidates
    real = m._polished
    try:
        def lowered(c):
            p = real(c)
            return M._Candidate(p.x, p.y, p.angle, p.score - 0.2, p.window, p.alt_angle)
        m._polished = lowered
        guarded = m._polished_near_best([M._Candidate(0, 0, 0, 0.9), M._Candidate(1, 1, 0, 0.5)])
        assert [c.score for c in guarded] == pytest.approx([0.7, 0.3])
    finally:
        del m._polished
