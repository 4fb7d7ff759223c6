"""Regression scenes for templates and locating on objects of the kinds that break simple
segmentation: printed photographs, labels, glossy highlights, textured, striped and dark
belts, objects darker than the belt, objects the belt's grey but of another texture, an
object cut by the ROI, uneven light. Each is rendered with exact ground truth.

For a scene class, a template is taught from a frame with the object under the camera (ROI:
the object's projected outline plus ``roi_margin_px``), then the object is placed at random
poses within the manipulator's reach and located; the errors are detection minus truth in the
calibration's grid frame. The truth of an object template is the object's centre (its area
centroid); that of a patch is the belt point the ROI centre showed when it was taught, carried
with the object. ``empty`` frames (the same belt and light, nothing on it) must find nothing.

Targets (``TARGETS``): position <= 0.2 mm, angle <= 0.05 deg, every object found, no find on an
empty belt. A class whose template cannot give its reference point to that accuracy
(``expect_refused``: an outline notched wherever the face looks like the belt) meets its
target when every match is refused with a reason and none is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tpmgen.vision.cards import Card, Highlight, Placed, StripedBelt
from tpmgen.vision.matching import Matcher
from tpmgen.vision.render import Lighting
from tpmgen.vision.scene import Belt, Hexagon, Scene, render_scene
from tpmgen.vision.template import Template

TARGETS = {"max_err_xy_m": 0.0002, "max_err_angle_deg": 0.05, "found_rate": 1.0, "empty_false_finds": 0}
REACH_X_M = 0.12
REACH_Y_M = (-0.09, 0.07)


@dataclass(frozen=True)
class SceneClass:
    name: str
    description: str
    make: object  # (x_m, y_m, angle_deg) -> Placed
    belt: Belt = field(default_factory=Belt)
    lighting: Lighting = field(default_factory=Lighting)
    roi_margin_px: int = 12
    cut_px: int = 0  # > 0: the ROI's right side cuts this far into the object (an occluded template)
    expect_kind: str = "object"
    expect_refused: bool = False  # its matches are refused with a reason (a ragged outline)


def _card(face, seed=0, width=0.086, length=0.054, highlight=None):
    return lambda x, y, a: Placed(Card(x, y, a, width, length, face=face, seed=seed), highlight)


def _glossy_hexagon(x, y, a):
    return Placed(Hexagon(x, y, a, 0.05, 0.008), Highlight())


SCENE_CLASSES = {c.name: c for c in (
    SceneClass("photo-card", "a card with a printed photograph and a white margin, textured belt", _card("photo", 0)),
    SceneClass("photo-bleed", "a photograph printed to the card's edge, textured belt (a patch: its outline is "
               "not closed)", _card("photo-bleed", 1), expect_kind="patch"),
    SceneClass("label", "a label with text and a logo, textured belt", _card("label", 2, 0.08, 0.05)),
    SceneClass("glossy", "a hexagonal prism with a specular highlight fixed under the lamp", _glossy_hexagon),
    SceneClass("striped-belt", "a photo card on a striped belt (stripes at 30 deg, 8 mm period)",
               _card("photo", 2), belt=StripedBelt()),
    SceneClass("dark-belt", "a label on a dark belt", _card("label", 3, 0.08, 0.05),
               belt=Belt(color_bgr=(24.0, 24.0, 26.0), texture_contrast=0.2)),
    SceneClass("darker-than-belt", "a plain dark plate on a light belt", _card("dark", 0, 0.07, 0.045),
               belt=Belt(color_bgr=(150.0, 158.0, 152.0), texture_contrast=0.08)),
    SceneClass("same-grey-texture", "a fine checker whose mean is the belt's grey, textured belt (refused)",
               _card("checker", 0, 0.07, 0.05), expect_refused=True),
    SceneClass("cut-by-roi", "a photo card taught with the ROI cutting 25 px into it (a patch)", _card("photo", 3),
               cut_px=25, expect_kind="patch"),
    SceneClass("uneven-light", "a photo card under strongly uneven light (gradient 2.5/m, vignetting 0.6)",
               _card("photo", 0), lighting=Lighting(gradient_per_m=(2.5, -2.0), vignetting=0.6)),
)}


def _glossy_at(hx, hy, sigma=0.012):
    return lambda x, y, a: Placed(Hexagon(x, y, a, 0.05, 0.008), Highlight(hx, hy, sigma))


# Variants of the classes above that the tests do not use (another stripe pitch and angle,
# another highlight place and size, other photographs printed to the edge, a coarser checker):
# for checking that a change holds for the class, not for its example (bench/bench_vision_robust.py).
VARIANT_CLASSES = {c.name: c for c in (
    SceneClass("striped-belt-5mm-60deg", "a photo card on a belt striped at 60 deg, 5 mm period", _card("photo", 1),
               belt=StripedBelt(stripe_period_m=0.005, stripe_angle_deg=60.0)),
    SceneClass("striped-belt-12mm-10deg", "a label on a belt striped at 10 deg, 12 mm period, contrast 0.5",
               _card("label", 4, 0.08, 0.05),
               belt=StripedBelt(stripe_period_m=0.012, stripe_angle_deg=10.0, stripe_contrast=0.5)),
    SceneClass("glossy-highlight-centre", "the glossy prism, the highlight under the camera's centre",
               _glossy_at(0.0, 0.0)),
    SceneClass("glossy-highlight-wide", "the glossy prism, a wider highlight (20 mm) elsewhere",
               _glossy_at(-0.04, 0.03, 0.02)),
    SceneClass("photo-bleed-astronaut", "another photograph printed to the edge", _card("photo-bleed", 0),
               expect_kind="patch"),
    SceneClass("photo-bleed-chelsea", "a third photograph printed to the edge, a smaller card",
               _card("photo-bleed", 2, 0.07, 0.05), expect_kind="patch"),
)}
ALL_CLASSES = {**SCENE_CLASSES, **VARIANT_CLASSES}


def render(cell, sc: SceneClass, placed: Placed | None, rng) -> np.ndarray:
    scene = Scene(objects=(), belt=sc.belt, lighting=sc.lighting, sensor=cell.scene.sensor,
                  supersample=cell.scene.supersample)
    extra = [] if placed is None else [placed.surface()]
    return render_scene(cell.camera, scene, 0.0, rng, extra_surfaces=extra)


def _outline_m(obj) -> np.ndarray:
    return obj.vertices() if isinstance(obj, Hexagon) else obj.corners()


@dataclass
class Taught:
    sc: SceneClass
    placed: Placed
    template: Template
    matcher: Matcher
    reference_belt_m: tuple[float, float]  # the template's reference point on the belt, as taught

    def truth(self, cell, obj) -> tuple[float, float, float]:
        """(x_m, y_m, angle_deg) in the grid frame where the matcher should find ``obj``."""
        t0 = self.placed.obj
        da = math.radians(obj.angle_deg - t0.angle_deg)
        qx, qy = self.reference_belt_m[0] - t0.x_m, self.reference_belt_m[1] - t0.y_m
        bx = obj.x_m + math.cos(da) * qx - math.sin(da) * qy
        by = obj.y_m + math.sin(da) * qx + math.cos(da) * qy
        x, y = cell.frame.from_belt(bx, by)
        a = float(cell.frame.angle_from_belt(obj.angle_deg) - cell.frame.angle_from_belt(t0.angle_deg))
        return float(x), float(y), a % self.matcher.features.period_deg


def teach(cell, sc: SceneClass, rng, kind: str = "auto") -> Taught:
    c = cell.camera.center_m
    placed = sc.make(float(c[0]), float(c[1]), float(rng.uniform(0, 360)))
    obj = placed.obj
    image = render(cell, sc, placed, rng)
    uv = cell.camera.project(np.c_[_outline_m(obj), np.full(len(_outline_m(obj)), obj.height_m)])
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - sc.roi_margin_px
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + sc.roi_margin_px
    if sc.cut_px:
        x1 = int(np.ceil(uv[:, 0].max())) - sc.cut_px
    roi = (int(x0), int(y0), int(x1 - x0), int(y1 - y0))
    template = Template.from_image(image, roi, source=f"{sc.name} teach frame", kind=kind)
    matcher = Matcher(template, cell.calibration, height_m=obj.height_m)
    if template.features.kind == "object":
        ref = (obj.x_m, obj.y_m)  # the object's area centroid
    else:  # the belt point the ROI centre showed (true camera, not the calibration)
        ref = cell.camera.pixel_to_world(roi[0] + (roi[2] - 1) / 2.0, roi[1] + (roi[3] - 1) / 2.0, obj.height_m)
    return Taught(sc, placed, template, matcher, (float(ref[0]), float(ref[1])))


def run_class(cell, name: str, trials: int, rng, empty_frames: int = 1) -> dict:
    """Teaches ``name``'s object and locates it at ``trials`` random poses; see the module doc."""
    sc = ALL_CLASSES[name]
    taught = teach(cell, sc, rng)
    rows = []
    for k in range(trials):
        obj = sc.make(float(rng.uniform(-REACH_X_M, REACH_X_M)), float(rng.uniform(*REACH_Y_M)),
                      float(rng.uniform(0, 360)))
        det = taught.matcher.locate(render(cell, sc, obj, rng))
        xt, yt, at = taught.truth(cell, obj.obj)
        row = {"found": det.found, "quality": det.quality, "score": det.score, "reason": det.reason}
        if det.found:
            p = det.period_deg
            row.update(err_xy_m=math.hypot(det.x_m - xt, det.y_m - yt),
                       err_angle_deg=abs((det.angle_deg - at + p / 2) % p - p / 2))
        rows.append(row)
    empty = [taught.matcher.locate(render(cell, sc, None, rng)) for _ in range(empty_frames)]
    found = [r for r in rows if r["found"]]
    out = {"name": name, "description": sc.description, "kind": taught.template.features.kind,
           "kind_reason": taught.template.features.reason, "expect_kind": sc.expect_kind,
           "symmetry": taught.template.features.symmetry, "trials": trials, "found": len(found),
           "max_err_xy_m": max((r["err_xy_m"] for r in found), default=float("nan")),
           "max_err_angle_deg": max((r["err_angle_deg"] for r in found), default=float("nan")),
           "empty_frames": empty_frames, "empty_false_finds": sum(d.found for d in empty),
           "empty_best_score": max((d.score for d in empty), default=0.0), "per_trial": rows}
    out["refused"] = sum(r["quality"] in ("ambiguous", "implausible", "uncertain") for r in rows)
    if sc.expect_refused:  # every match refused with a reason, none reported
        out["targets_met"] = bool(out["refused"] == trials and not found and out["empty_false_finds"] == 0)
    else:
        out["targets_met"] = bool(out["found"] == trials and out["empty_false_finds"] == 0 and found
                                  and out["max_err_xy_m"] <= TARGETS["max_err_xy_m"]
                                  and out["max_err_angle_deg"] <= TARGETS["max_err_angle_deg"])
    return out
