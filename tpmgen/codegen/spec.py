"""The one plain data object the templates are rendered from.

Built from the rig and the symbolic layer; its canonical JSON is hashed, and the hash is
written into the generated header, so equal specifications give byte-identical output.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

from tpmgen import __version__
from tpmgen.codegen import abi, contracts
from tpmgen.codegen.blocks import print_block, print_step_block
from tpmgen.model.formulas import (all_blocks, constant_macros, constants_for_header, controller_constants,
                                         controller_step_blocks, integer_constants)
from tpmgen.codegen.printer import PRECISIONS
from tpmgen.model import step_order

GENERATOR_VERSION = __version__


def _plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def build_spec(rig, precision: str) -> dict:
    """Everything the templates need for one precision, as plain JSON-able data."""
    prec = PRECISIONS[precision]
    macros = constant_macros()
    blocks = [_plain(print_block(b, prec, macros)) for b in all_blocks(rig)]
    spec = {
        "generator": "tpmgen",
        "generator_version": GENERATOR_VERSION,
        "rig_name": rig.name,
        "rig_hash": rig.hash,
        "precision": {"name": prec.name, "ctype": prec.ctype, "suffix": prec.suffix},
        "real_constants": [
            {"name": n, "value": v if isinstance(v, str) else prec.literal(v), "unit": u, "doc": d}
            for n, v, u, d in constants_for_header(rig, precision)
        ],
        "integer_constants": [{"name": n, "value": v, "doc": d} for n, v, d in integer_constants(rig)],
        "status_codes": [{"name": n, "value": v, "doc": d} for n, v, d in abi.STATUS_CODES],
        "structs": [dict(_plain(st), c_fields=[dict(decl=abi.c_field(f), doc=abi.field_doc(f)) for f in st.fields])
                    for st in abi.STRUCTS],
        "functions": [dict(_plain(fn), prototype=abi.prototype(fn),
                           requires=list(abi.acsl_requires(fn)) + contracts.extra_requires(fn.name),
                           ensures=contracts.ensures(fn.name),
                           target=abi.runs_on_target(fn)) for fn in abi.FUNCTIONS],
        "contracts": {"volts_in_range": contracts.VOLTS_IN_RANGE,
                      "volts_in_range_below_i": contracts.VOLTS_IN_RANGE_BELOW_I, "volts_safe": contracts.VOLTS_SAFE,
                      "volts_reaction": contracts.VOLTS_REACTION,
                      "volts_centre_class": contracts.VOLTS_CENTRE_CLASS,
                      "adaptive_laws": contracts.ADAPTIVE_LAWS, "adaptive_in_bounds": contracts.ADAPTIVE_IN_BOUNDS,
                      "adaptive_one": contracts.ADAPTIVE_ONE, "alpha_one": contracts.ALPHA_ONE},
        "acsl_predicates": ([abi.acsl_initialized_predicate(st) for st in abi.STRUCTS]
                            + contracts.acsl_real_predicates(precision)),
        "blocks": {b["name"]: b for b in blocks},
        "formulas": {b["name"]: b for b in (print_step_block(f, prec, macros) for f in controller_step_blocks(rig))},
        "controller": dict(controller_constants(rig),
                           km_window=_km_window(rig),
                           gains=[dict(g, literal=macros.get(g["name"]) or prec.literal(g["value"]))
                                  for g in controller_constants(rig)["gains"]],
                           **{key: [prec.literal(c) for c in controller_constants(rig)[key]]
                              for key in ("centres", "upper_factors", "lower_factors", "height_factors")
                              if key in controller_constants(rig)}),
        "laws": [{"name": n, "value": v, "doc": d} for n, v, d in abi.LAW_CODES],
        "faults": [{"name": n, "value": v, "doc": d} for n, v, d in abi._fault_codes()],
        "supervisor_limits": _supervisor_limits(rig, prec),
        "state_bounds": _state_bounds(rig, prec),
        "brake_faults": _brake_faults(),
        "gain_ranges": _gain_ranges(prec),
        "step_segments": step_segments(),
        "law_output_gains": _law_output_gains(),
        "feedforward_gains": {"model": list(step_order.FEEDFORWARD_MODEL_GAINS),
                              "kinematic": list(step_order.FEEDFORWARD_KINEMATIC_GAINS)},
        "zero_state": list(step_order.ZERO_STATE),
        "plant_events": _plant_events(),
    }
    spec["spec_hash"] = spec_hash(spec)
    return spec


def _law_c(law: str) -> str:
    return next(name for name, _, n in abi.LAW_CODES if n == law)


def step_segments(order=None) -> list[dict]:
    """The step table (tpmgen.model.step_order) as the template emits it: runs of one scope,
    each row with its C condition (the laws that run it, the gain or value that gates it)
    and its place in its choice's if-chain."""
    from tpmgen.model import step_order as so

    order = so.STEP_ORDER if order is None else tuple(order)
    bad = so.check_order(order)
    if bad:
        raise ValueError("step table: " + "; ".join(bad))
    from tpmgen.controller_config import LAWS

    rows = []
    for k, s in enumerate(order):
        law_c = None if set(s.laws) == set(LAWS) else " || ".join(f"ctrl->law == {_law_c(law)}" for law in s.laws)
        gate_c = None
        if s.gate is not None:
            gate_c = f"g->{s.gate[1]}" if s.gate[0] == "gain" else s.gate[1]
        position = None
        if s.choice is not None:
            prev_same = k > 0 and order[k - 1].choice == s.choice
            next_same = k + 1 < len(order) and order[k + 1].choice == s.choice
            position = "middle" if prev_same and next_same else "last" if prev_same else "first"
        rows.append({"name": s.name, "scope": s.scope, "doc": s.doc, "law_c": law_c, "gate_c": gate_c,
                     "off": list(s.off), "choice": s.choice, "choice_position": position})
    return [{"scope": scope, "stages": [r for r in rows if r["name"] in {s.name for s in stages}]}
            for scope, stages in so.segments(order)]


def _law_output_gains() -> list[dict]:
    """Each law's output-stage gains (tpmgen.model.step_order.LAW_OUTPUT_GAINS), per law."""
    from tpmgen.controller_config import LAWS
    from tpmgen.model.step_order import LAW_OUTPUT_GAINS

    return [{"law_c": _law_c(law), "gains": [[role, per_law[law]] for role, per_law in LAW_OUTPUT_GAINS.items()]}
            for law in LAWS]
def _plant_events() -> dict:
    """The plant's events (tpmgen.model.plant.EVENTS): the C plant's event kinds, by code."""
    from tpmgen.model import plant as mp

    return {"kinds": [{"name": f"EVENT_{kind.upper()}", "value": code,
                       "events": [e.name for e in mp.EVENTS if e.kind == kind]}
                      for code, kind in enumerate(mp.EVENT_KINDS)],
            "events": [{"name": e.name, "kind": e.kind, "counted": e.counted, "located_by": e.located_by,
                        "reached": e.reached} for e in mp.EVENTS]}


def _brake_faults() -> list[str]:
    """The fault codes whose reaction is the valve class's brake (tpmgen.symbolic.supervisor_reaction)."""
    from tpmgen.symbolic.supervisor_reaction import BRAKE_FAULTS

    return list(BRAKE_FAULTS)


def _supervisor_limits(rig, prec) -> list[dict]:
    from tpmgen.symbolic.supervisor import limits

    return [{"name": f"TPM_SUP_{lim.name}", "value": f"{int(lim.value)}U" if lim.integer else prec.literal(lim.value),
             "unit": lim.unit, "doc": lim.doc} for lim in limits(rig)]


def _state_bounds(rig, prec) -> list[dict]:
    """The supervisor's state check (tpmgen.symbolic.state_bounds): each real field of
    tpm_controller as its first element, its element count and its bound."""
    from tpmgen.symbolic.state_bounds import state_bounds

    sizes = {"TPM_N_ACTUATORS": 3, "TPM_N_RULES": rig.controller.ait2fc.rules}
    out = []
    for b in state_bounds(rig):
        st = abi.struct("tpm_controller")
        *outer, last = b.field.split(".")
        for name in outer:
            st = abi.struct(next(f.ctype for f in st.fields if f.name == name))
        f = next(f for f in st.fields if f.name == last)
        dims = [sizes[d] if isinstance(d, str) and d in sizes else d for d in f.shape]
        if not all(isinstance(d, int) for d in dims):
            from tpmgen.symbolic.supervisor import limit_values

            dims = [int(limit_values(rig)[d[len("TPM_SUP_"):]]) if isinstance(d, str) else d for d in dims]
        count = 1
        for d in dims:
            count *= int(d)
        out.append({"first": f"&ctrl->{b.field}" + "[0]" * len(dims), "count": count,
                    "bound": prec.literal(b.bound), "field": b.field, "unit": b.unit})
    return out


def _gain_ranges(prec) -> list[dict]:
    """The gains table's ranges (tpmgen.symbolic.controller.GAIN_RANGES) for gains_valid."""
    from tpmgen.symbolic.controller import GAIN_RANGES

    return [{"name": n, "lo": prec.literal(lo), "hi": prec.literal(hi), "lo_op": ">" if lo_open else ">=",
             "hi_op": "<" if hi_open else "<="} for n, (lo, hi, lo_open, hi_open) in GAIN_RANGES.items()]


def _km_window(rig) -> int:
    """Rules of the firmware's unrolled type reduction (tpm_fuzzy.c): the most the membership
    window holds for the rig's upper width (triangular), all of them for gaussian sets."""
    from tpmgen.symbolic import fuzzy as sf

    from tpmgen.controller_config import rule_base

    a = rig.controller.ait2fc
    if a.membership != "triangular" or rule_base(a).own:    # every rule evaluated
        return a.rules
    return sf.triangular_window_rules(a.upper_width, a.rules)


def spec_hash(spec: dict) -> str:
    body = {k: v for k, v in spec.items() if k != "spec_hash"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
