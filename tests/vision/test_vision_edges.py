import math

import cv2
import numpy as np
import pytest

from tpmgen.vision.edges import EdgeModel
from tpmgen.vision.matching import Matcher
from tpmgen.vision.template import Template

SS = 16  # supersampling: the polygon's pixel coverage is exact to about 1/SS^2


def _polygon_image(centre, radius, angle_deg, sides, size=(480, 400), inside=190.0, outside=60.0, blur=0.8):
    a = np.radians(angle_deg) + np.arange(sides) * 2 * np.pi / sides
    pts = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)
    big = np.zeros((size[1] * SS, size[0] * SS), np.uint8)
    # vertices to 1/256 of a supersample: the edges' directions are exact to ~1e-5 deg
    cv2.fillPoly(big, [np.round(((pts + 0.5) * SS - 0.5) * 256).astype(np.int32)], 255, cv2.LINE_8, shift=8)
    cover = cv2.resize(big.astype(np.float32) / 255.0, size, interpolation=cv2.INTER_AREA)
    img = outside + (inside - outside) * cover
    return cv2.GaussianBlur(img, (0, 0), blur) if blur > 0 else img


def _quantized(img, rng=None, noise=0.0):
    if noise:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("sides, angle_deg", [(6, 7.3), (6, -23.6)])
def test_edge_refined_angle_of_a_polygon(sides, angle_deg):
    """Straight edges give the rotation of a clean hexagon to within 0.01 deg."""
    tpl = Template.from_image(_quantized(_polygon_image((240.0, 200.0), 80.0, 0.0, sides)), (145, 105, 191, 191))
    matcher = Matcher(tpl, image_size=(480, 400))
    assert matcher.edges is not None and len(matcher.edges.edges) == sides
    frame = _quantized(_polygon_image((251.3, 188.6), 80.0, angle_deg, sides))
    det = matcher.locate(frame)
    period = 360.0 / sides
    err = (det.angle_deg - angle_deg + period / 2) % period - period / 2
    assert det.found and abs(err) < 0.01
    plain = Matcher(tpl, image_size=(480, 400), edge_refine=False).locate(frame)
    assert plain.u_px == pytest.approx(det.u_px) and plain.v_px == pytest.approx(det.v_px)  # angle only


def test_no_edge_model_without_straight_edges():
    yy, xx = np.mgrid[0:200, 0:200]
    disc = np.where((xx - 99.5) ** 2 + (yy - 99.5) ** 2 < 60.0**2, 190, 60).astype(np.uint8)
    tpl = Template.from_image(cv2.GaussianBlur(disc, (0, 0), 0.8), (20, 20, 160, 160))
    assert tpl.features.kind == "object"
    assert EdgeModel.from_template(tpl.image.astype(np.float32), tpl.features) is None


def _band_brute_force(image, segment, valid, in_px, out_px):
    """Every pixel of the image, tested one by one (what the row walk must give)."""
    from tpmgen.vision import edges

    h, w = image.shape
    p, t, n = (np.asarray(a, float) for a in segment[:3])
    half = 0.5 * segment[3] * (1.0 - 2.0 * edges.TRIM)
    yy, xx = np.mgrid[0:h, 0:w]
    rx, ry = xx - p[0], yy - p[1]
    s, d = rx * t[0] + ry * t[1], rx * n[0] + ry * n[1]
    sel = (np.abs(s) <= half) & (d <= out_px) & (d >= -in_px)
    if valid is not None:
        sel &= valid > 0
    return s[sel], d[sel], image[sel]


def test_band_pixels_are_exactly_the_band():
    """The row walk finds the same pixels as testing every pixel: slanted, axis-parallel and
    clipped segments, with and without a validity mask."""
    from tpmgen.vision.edges import _band_pixels

    rng = np.random.default_rng(8)
    image = rng.uniform(0, 255, (90, 120)).astype(np.float32)
    valid = (rng.uniform(size=image.shape) > 0.2).astype(np.float32)
    segments = []
    for ang in (0.0, 90.0, 180.0, 33.7, -61.2, 45.0, 1e-7, 89.99999):
        a = math.radians(ang)
        t = np.array([math.cos(a), math.sin(a)])
        segments.append((rng.uniform([10, 10], [110, 80]), t, np.array([t[1], -t[0]]), float(rng.uniform(20, 90))))
    segments.append((np.array([2.0, 45.3]), np.array([0.0, 1.0]), np.array([-1.0, 0.0]), 60.0))  # off the left side
    segments.append((np.array([60.2, 88.7]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), 50.0))  # the bottom row
    for mask, band in ((None, (5.0, 3.0)), (valid, (5.0, 2.5)), (None, (3.3, 1.7))):
        seg, s, d, v, _ = _band_pixels(image, segments, mask, *band)
        for k, segment in enumerate(segments):
            s_ref, d_ref, v_ref = _band_brute_force(image, segment, mask, *band)
            assert np.count_nonzero(seg == k) == len(s_ref) > 0
            np.testing.assert_array_equal(s[seg == k], s_ref)  # same pixels, row by row
            np.testing.assert_array_equal(d[seg == k], d_ref)
            np.testing.assert_array_equal(v[seg == k], v_ref)


def test_template_edges_measure_no_rotation_of_the_template_itself(cell):
    """The template's edges are fitted in the same band, centred on the edge, as a frame's:
    placed on the template at zero rotation, the refinement must find no rotation. (Fitted in a
    band about the pixel polygon, which runs about a pixel inside the edge, they disagreed
    with the frame's fit by 0.004 deg on this cell and by 0.027 deg on another.)"""
    from tpmgen.vision.matching import symmetrized

    m = cell.matcher
    image, feats = m.space.prepare_template(cell.template)
    image, feats = symmetrized(image, feats)
    ref = feats.reference_px
    assert len(m.edges.edges) == 6
    corr = m.edges.angle_correction(image.astype(np.float32), 0.0, ref[0], ref[1])
    assert corr is not None and abs(math.degrees(corr)) < 1e-3


def _clean_nadir_errors(cell, step_deg=10.0):
    """Angle errors of the taught hexagon under the camera, turned through one period, on
    frames without sensor noise, JPEG or belt texture (only the optics' blur): whatever the
    angle then depends on is the measurement's own bias."""
    from dataclasses import replace

    from tpmgen.vision.render import Sensor
    from tpmgen.vision.scene import Hexagon, Scene, render_scene

    clean = Scene(belt=replace(cell.scene.belt, texture_contrast=0.0),
                  sensor=Sensor(read_noise=0.0, shot_noise=0.0, jpeg_quality=None))
    t = cell.teach
    errs = []
    for da in np.arange(0.0, 60.0, step_deg):
        hexagon = Hexagon(t.x_m, t.y_m, t.angle_deg + da, t.radius_m, t.height_m)
        det = cell.matcher.locate(render_scene(cell.camera, replace(clean, objects=(hexagon,)), 0.0, 0))
        errs.append((det.angle_deg - cell.truth(hexagon)[2] + 30.0) % 60.0 - 30.0)
    return np.array(errs)


def test_plane_view_resampling_adds_no_orientation_bias(cell):
    """The template and the pixels the edge fit reads are resampled with Lanczos (8 x 8)
    interpolation. With cubic interpolation its error, which varies along an edge with the edge's phase against
    the camera's pixels, turned the fitted edges by an amount that depends on the object's
    orientation and place: 0.026 deg peak to peak over one period at the nadir on this cell
    (0.020 and 0.016 on two others), and the template inherited the value at its own pose as
    a constant offset. Lanczos leaves 0.006 deg here (0.005 and 0.003)."""
    errs = _clean_nadir_errors(cell)
    assert np.ptp(errs) < 0.01, errs


def test_edge_sampler_gives_the_lanczos_plane_view(cell):
    """``PlaneSpace.sampler`` resamples only the pixels asked for, straight from the frame: the
    same values as a Lanczos remap of the whole window, and 0 where the map leaves the frame."""
    from tpmgen.vision.grayscale import LazyGray, to_gray
    from tpmgen.vision.scene import Hexagon

    space = cell.matcher.space
    frame = cell.render([Hexagon(0.02, -0.03, 11.0, cell.teach.radius_m, cell.teach.height_m)], rng=3)
    gray = to_gray(frame)
    x0, y0, n = 300, 200, 64
    full = cv2.remap(gray.astype(np.float32), space.map_u[y0:y0 + n, x0:x0 + n], space.map_v[y0:y0 + n, x0:x0 + n],
                     cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_REPLICATE)
    rng = np.random.default_rng(0)
    xs, ys = rng.integers(0, n, 3000), rng.integers(0, n, 3000)
    got = space.sampler(LazyGray(frame), x0, y0)(xs, ys)
    np.testing.assert_allclose(got, full[ys, xs], atol=1e-3)
    off = space.sampler(LazyGray(frame), -50, -50)(np.array([0, 1]), np.array([0, 0]))
    np.testing.assert_array_equal(off, 0.0)
