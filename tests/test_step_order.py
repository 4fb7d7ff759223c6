"""The order of a controller step is one table (tpmgen.model.step_order.STEP_ORDER), and both
backends follow it: the reference runs its rows in order, the C template emits them in order.
A backend that departs from the table, or a table whose rows read what no earlier row wrote,
fails here."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import jinja2
import numpy as np
import pytest

from tpmgen import config
from tpmgen.controller_config import LAWS
from tpmgen.model import step_order as so
from tpmgen.reference import controller as rc

REPO = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"/\* Stage (\w+):")
NAMES = [s.name for s in so.STEP_ORDER]


def _moved(order, name, before):
    """The table with row ``name`` moved in front of row ``before``."""
    rows = [s for s in order if s.name != name]
    row = next(s for s in order if s.name == name)
    k = next(i for i, s in enumerate(rows) if s.name == before)
    return tuple(rows[:k] + [row] + rows[k:])


def _step_markers(c_text: str) -> list[str]:
    """The stage markers inside tpm_controller_step, in source order."""
    body = c_text[c_text.index("tpm_status tpm_controller_step("):]
    return MARKER.findall(body)


@pytest.fixture(scope="module")
def rig():
    return config.load_rig()


def test_the_table_is_sound():
    assert so.check_order() == []
    # Every law runs exactly one row of the law choice.
    for law in LAWS:
        assert [s.name for s in so.stages_for(law) if s.choice == "law"] == [
            {"pid": "pid", "smc": "smc"}.get(law, "ait2fc_stfsmc")]


def test_a_row_that_reads_before_it_is_written_is_refused():
    bad = _moved(so.STEP_ORDER, "tracking_errors", "measurement")
    problems = so.check_order(bad)
    assert any("'tracking_errors'" in p and "reads" in p and "x" in p for p in problems), problems
    split = _moved(so.STEP_ORDER, "pid", "shared_signals")
    assert any("choice 'law'" in p and "consecutive" in p for p in so.check_order(split))
    short = tuple(s for s in so.STEP_ORDER if s.name != "smc")
    assert any("partition" in p for p in so.check_order(short))


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_generated_step_follows_the_table(precision):
    text = (REPO / "generated_c" / precision / "tpm_controller.c").read_text(encoding="utf-8")
    assert _step_markers(text) == NAMES


@pytest.mark.parametrize("law", LAWS)
def test_the_reference_step_runs_the_table(rig, law):
    ctrl = rc.Controller(rig, law=law)
    ref = np.tile([0.1, 0.01, 0.0, 0.0], (3, 1))
    meas = np.tile([0.099, 3.0e5, 2.9e5], (3, 1))
    ctrl.step(ref, meas)
    # The default rig's gates are all open: the law's rows, every one of them, in order.
    assert ctrl.stages_run == [s.name for s in so.stages_for(law)]
    # A gate closed (the SMC's estimate has its own weight): its row does not run and its
    # "off" values are 0.
    ctrl.set_gains({rc.sc.w_pa_smc if law == "smc" else rc.sc.w_pa: 0.0})
    ctrl.step(ref, meas)
    assert ctrl.stages_run == [s.name for s in so.stages_for(law) if s.name != "pressure_acceleration"]
    assert np.all(ctrl.last["a_model"] == 0.0)


def test_the_reference_follows_a_changed_table(rig, monkeypatch):
    """The output gains moved in front of the law (they read nothing the law writes): the
    reference runs the rows in the new order, with the same volts."""
    ref = np.tile([0.1, 0.01, 0.0, 0.0], (3, 1))
    meas = np.tile([0.099, 3.0e5, 2.9e5], (3, 1))
    before = rc.Controller(rig).step(ref, meas)
    moved = _moved(so.STEP_ORDER, "output_gains", "ait2fc_stfsmc")
    assert so.check_order(moved) == []
    monkeypatch.setattr(rc, "STEP_ORDER", moved)
    ctrl = rc.Controller(rig)
    after = ctrl.step(ref, meas)
    assert ctrl.stages_run == [s.name for s in so.stages_for("ait2fc-stfsmc", moved)]
    assert ctrl.stages_run != [s.name for s in so.stages_for("ait2fc-stfsmc")]
    np.testing.assert_array_equal(after, before)


def test_a_row_without_a_stage_method_fails_the_reference(rig, monkeypatch):
    extra = so.STEP_ORDER + (so.Stage("not_a_stage", so.STEP, "nothing", (), ()),)
    monkeypatch.setattr(rc, "STEP_ORDER", extra)
    with pytest.raises(AttributeError, match="_stage_not_a_stage"):
        rc.Controller(rig)


@pytest.fixture(scope="module")
def rendered(rig):
    """The controller template rendered from one spec with the table and with changed tables."""
    from tpmgen.codegen.render import environment
    from tpmgen.codegen.spec import build_spec, step_segments

    spec = build_spec(rig, "double")
    template = environment("double").get_template("tpm_controller.c.j2")

    def render(order):
        return template.render(spec=dict(spec, step_segments=step_segments(order)))

    return render


def test_a_changed_table_changes_the_generated_step(rendered):
    plain = rendered(so.STEP_ORDER)
    assert _step_markers(plain) == NAMES
    moved = _moved(so.STEP_ORDER, "output_gains", "ait2fc_stfsmc")
    text = rendered(moved)
    assert text != plain
    assert _step_markers(text) == [s.name for s in moved]
    # The C of the moved row moved with it: the output gains come before the law's if-chain.
    body = text[text.index("tpm_status tpm_controller_step("):]
    assert body.index("blend = g->u_blend;") < body.index("u = ait2fc_stfsmc(")
    # A gate added to a row wraps its block in the gate's condition.
    gated = tuple(dataclasses.replace(s, gate=("gain", "k_ffv")) if s.name == "boundary_layer" else s
                  for s in so.STEP_ORDER)
    assert "if (g->k_ffv != 0.0) {\n        tpm__f_boundary_layer(" in rendered(gated)


def test_a_row_without_a_c_block_fails_the_render(rendered):
    extra = so.STEP_ORDER + (so.Stage("not_a_stage", so.STEP, "nothing", (), ()),)
    with pytest.raises(jinja2.UndefinedError, match="not_a_stage"):
        rendered(extra)


def test_an_unsound_table_is_refused_by_the_generator():
    from tpmgen.codegen.spec import step_segments

    with pytest.raises(ValueError, match="tracking_errors"):
        step_segments(_moved(so.STEP_ORDER, "tracking_errors", "measurement"))


def test_the_docs_list_the_stages_in_the_table_order():
    """docs/controller.md's paragraph on the step order names every stage, in order."""
    text = (REPO / "docs" / "controller.md").read_text(encoding="utf-8")
    para = text[text.index("The stages, in order:"):]
    para = para[:para.index("\n\n")]
    named = [n for n in re.findall(r"`(\w+)`", para) if n in NAMES]
    assert named == NAMES
