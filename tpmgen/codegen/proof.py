"""The analysis entry points of the proof (docs/proof.md), derived from the ABI table.

One entry point per public function that runs on the target (abi.runs_on_target). Each drives
its function with every input the C API admits:

- a real passed in, or a real field of a struct passed in: any finite value (docs/proof.md,
  "Non-finite inputs", says why not NaN and infinities); an integer: any value;
- a message (an array sized by another argument): any bytes, and any length up to
  MESSAGE_BYTES, in a buffer of exactly that many bytes, so a read past the length is an
  out-of-bounds alarm;
- a struct that is a function's state (passed inout): as it can be after any sequence of
  calls, i.e. its _init with any inputs, then a loop, as long as the analysis likes, over every
  function that takes that state inout, each with any inputs (the analysis widens it to an
  invariant).

After the call, assertions state what each output satisfies: a real output of a successful
call is finite; the properties of PROPERTIES besides.
"""

from __future__ import annotations

from tpmgen.codegen import abi
from tpmgen.codegen import contracts

# Longest message the command entry points hand over (longer than any the decoder accepts).
MESSAGE_BYTES = 300

# Functional properties asserted after the call, per function (ACSL over the entry point's
# locals: the arguments by name, `status` the result, `before` the state before the call).
# The valve class's faults (tpmgen.symbolic.supervisor_reaction.BRAKE_FAULTS): their reaction
# is the brake within [TPM_SUP_BRAKE_V_LO, TPM_SUP_BRAKE_V_HI], every other fault's the centre.
_BRAKE_CLASS_BEFORE = contracts.brake_class("before.supervisor.fault")
_LATCHED_BEFORE = "before.supervisor.fault != TPM_FAULT_NONE"

PROPERTIES: dict[str, tuple[tuple[str, str], ...]] = {
    "tpm_controller_step": tuple(
        [(f"volts in [0, 10] (actuator {i})",
          f"\\is_finite(volts[{i}]) && TPM_VOLTAGE_MIN_V <= volts[{i}] <= TPM_VOLTAGE_MAX_V")
         for i in range(3)]
        # The step's ensures (tpmgen.codegen.contracts, proven by WP) as Eva assertions: a
        # latched fault is never a success (TPM_E_FAULT, or TPM_E_RANGE for a chamber
        # pressure <= 0), and its reaction holds.
        + [("a latched fault is not a success", f"{_LATCHED_BEFORE} ==> status != TPM_OK")]
        + [(f"a latched fault holds the safe state (actuator {i})",
            f"{_LATCHED_BEFORE} && !{_BRAKE_CLASS_BEFORE} ==> volts[{i}] == TPM_VOLTAGE_CENTRE_V") for i in range(3)]
        + [(f"a latched valve-class fault holds the brake's band (actuator {i})",
            f"{_BRAKE_CLASS_BEFORE} ==> TPM_SUP_BRAKE_V_LO <= volts[{i}] <= TPM_SUP_BRAKE_V_HI") for i in range(3)]
        + [("a latched fault stays latched", f"{_LATCHED_BEFORE} ==> "
            "ctrl.supervisor.fault == before.supervisor.fault")]),
    "tpm_controller_tick": tuple(
        (f"a fault gives the safe state (actuator {i})",
         f"status == TPM_E_FAULT ==> volts[{i}] == TPM_VOLTAGE_CENTRE_V") for i in range(3)),
}

# Outputs a successful call leaves untouched (the ABI table's doc): no "finite on success"
# assertion for them (the entry point's buffer is uninitialised).
UNTOUCHED_ON_SUCCESS: dict[str, tuple[str, ...]] = {
    "tpm_controller_tick": ("volts",),
}

# Eva partitions (ACSL `split`, no code) on the prepared state before the call: each latched
# fault's step is analysed apart, so that the assertions relating the state before and after
# the call hold per fault (the analysis is non-relational).
SPLITS: dict[str, tuple[str, ...]] = {
    "tpm_controller_step": ("ctrl.supervisor.fault",),
}


def _dims(arg: abi.Arg, sizes: dict[str, str]) -> str:
    return "".join(f"[{sizes.get(d, d) if isinstance(d, str) else d}]" for d in arg.shape)


def _elements(name: str, shape: tuple) -> list[str]:
    """Every element of a fixed-shape array as C lvalues."""
    out = [name]
    for d in shape:
        n = {"TPM_N_ACTUATORS": 3, "TPM_N_RULES": None}.get(d, d) if isinstance(d, str) else d
        if n is None:
            return []
        out = [f"{e}[{i}]" for e in out for i in range(int(n))]
    return out


def _length_args(fn: abi.Function) -> set[str]:
    return {d for a in fn.args for d in a.shape if isinstance(d, str) and d.islower()}


def _declare_inputs(fn: abi.Function, state: str | None, history: bool = False) -> tuple[list[str], list[str]]:
    """Declarations and the call's argument list for fn with any inputs; `state` names the
    argument already prepared (a pointer in scope called `state`). A message buffer is
    malloc'd of exactly its length (Eva then checks every read against that length); in a
    history's loop (`history`) it is one static buffer of the largest length instead, since
    a fresh base per length and per widening iteration keeps the analysis from finishing."""
    lines: list[str] = []
    call: list[str] = []
    lengths = _length_args(fn)
    for a in fn.args:                 # the lengths first: the buffers are made of that size
        if a.name in lengths:
            lines.append(f"{abi.c_type(a.ctype)} {a.name} = Frama_C_unsigned_int_interval(0u, TPM_PROOF_MESSAGE_BYTES);")
            lines.append(f"/*@ split {a.name}; */")
    for a in fn.args:
        if state is not None and a.ctype == state and a.direction == "inout":
            call.append("state")
            continue
        ctype = abi.c_type(a.ctype)
        if a.name in lengths:
            call.append(a.name)
        elif any(isinstance(d, str) and d.islower() for d in a.shape):
            length = next(d for d in a.shape if isinstance(d, str) and d.islower())
            lines.append(f"static {ctype} {a.name}[TPM_PROOF_MESSAGE_BYTES];" if history
                         else f"{ctype} *{a.name} = malloc({length});")
            lines.append(f"Frama_C_make_unknown((char *){a.name}, {length});")
            call.append(a.name)
        elif a.direction == "in" and not a.shape and a.ctype == "i32":
            lines.append(f"{ctype} {a.name} = Frama_C_int_interval(INT32_MIN, INT32_MAX);")
            call.append(a.name)
        elif a.direction == "in" and not a.shape and a.ctype == "u32":
            lines.append(f"{ctype} {a.name} = Frama_C_unsigned_int_interval(0u, UINT32_MAX);")
            call.append(a.name)
        elif a.direction == "in" and a.ctype.startswith("tpm_"):
            lines.append(f"{ctype} {a.name};")
            lines.append(f"tpm_proof_any_{a.ctype[4:]}(&{a.name});")
            call.append(f"&{a.name}")
        elif a.direction == "in" and a.ctype == "real" and a.shape:
            lines.append(f"{ctype} {a.name}{_dims(a, {})};")
            lines.append(f"tpm_proof_reals((tpm_real *){a.name}, sizeof({a.name}) / sizeof(tpm_real));")
            call.append(a.name)
        elif a.direction == "in" and a.ctype == "real":
            lines.append(f"{ctype} {a.name} = TPM_PROOF_REAL();")
            call.append(a.name)
        elif a.direction == "in":
            lines.append(f"{ctype} {a.name}{_dims(a, {})};")
            lines.append(f"TPM_PROOF_ANY({a.name});")
            call.append(a.name)
        else:
            lines.append(f"{ctype} {a.name}{_dims(a, {})};")
            call.append(a.name if a.shape else f"&{a.name}")
    return lines, call


def _constructor(st_name: str, functions) -> abi.Function | None:
    for fn in functions:
        if fn.name.endswith("_init") and any(a.ctype == st_name and a.direction == "out" for a in fn.args):
            return fn
    return None


def _mutators(st_name: str, functions) -> list[abi.Function]:
    return [fn for fn in functions if any(a.ctype == st_name and a.direction == "inout" for a in fn.args)]


def _call_block(fn: abi.Function, state: str | None, result: str) -> list[str]:
    """One call of fn with any inputs, in a history's loop: a length split on for the call
    (each message length its own state through the decoder) is merged after it, so that the
    history's later calls and iterations are not analysed once per length (up to
    TPM_PROOF_MESSAGE_BYTES + 1 times)."""
    decls, call = _declare_inputs(fn, state, history=True)
    # An annotation belongs to the statement after it: each merge is followed by one (an
    # assignment: the parser drops a statement without effect).
    merges = [line for n in sorted(_length_args(fn)) for line in (f"/*@ merge {n}; */", f"{n} = 0u;")]
    return ["{", *decls, f"{result}{fn.name}({', '.join(call)});", *merges, "}"]


def prepared_states(functions) -> list[dict]:
    """For each struct that a target function keeps as its state: how to make it as it can be
    after any sequence of calls."""
    out = []
    names = sorted({a.ctype for fn in functions for a in fn.args
                    if a.ctype.startswith("tpm_") and a.direction == "inout"})
    for st_name in names:
        ctor = _constructor(st_name, functions)
        if ctor is None:
            raise ValueError(f"{st_name}: a target function keeps it as state, but no *_init makes it")
        ctor_decls, ctor_call = _declare_inputs(ctor, None)
        ctor_call = ["state" if a.ctype == st_name and a.direction == "out" else c
                     for a, c in zip(ctor.args, ctor_call)]
        ctor_decls = [d for d in ctor_decls if not d.startswith(f"{st_name} ")]
        mutators = _mutators(st_name, functions)
        cases = []
        for k, fn in enumerate(mutators):
            cases.append({"index": k, "name": fn.name, "lines": _call_block(fn, st_name, "(void)")})
        out.append({"struct": st_name, "constructor": ctor.name,
                    "constructor_lines": [*ctor_decls, f"status = {ctor.name}({', '.join(ctor_call)});"],
                    "cases": cases})
    return out


def _assertions(fn: abi.Function) -> list[dict]:
    out = []
    for a in fn.args:
        if a.direction == "in" or a.ctype != "real":
            continue
        if any(isinstance(d, str) and d.islower() for d in a.shape):
            continue
        if a.name in UNTOUCHED_ON_SUCCESS.get(fn.name, ()):
            continue
        for e in _elements(a.name, a.shape) if a.shape else [a.name]:
            out.append({"what": f"{a.name} finite on success", "acsl": f"status == TPM_OK ==> \\is_finite({e})"})
    for what, acsl in PROPERTIES.get(fn.name, ()):
        out.append({"what": what, "acsl": acsl})
    return out


def _field_lines(f: abi.Field) -> list[str]:
    lhs = f"p->{f.name}"
    if f.ctype == "real" and f.shape:
        return [f"tpm_proof_reals((tpm_real *){lhs}, sizeof({lhs}) / sizeof(tpm_real));"]
    if f.ctype == "real":
        return [f"{lhs} = TPM_PROOF_REAL();"]
    if f.ctype.startswith("tpm_") and not f.shape:
        return [f"tpm_proof_any_{f.ctype[4:]}(&{lhs});"]
    return [f"TPM_PROOF_ANY({lhs});"]


def input_structs(functions) -> list[dict]:
    """Fillers of the structs passed in (and the structs inside them), any value in each field."""
    wanted = [a.ctype for fn in functions for a in fn.args if a.ctype.startswith("tpm_") and a.direction == "in"]
    order: list[str] = []

    def visit(name: str) -> None:
        if name in order:
            return
        for f in abi.struct(name).fields:
            if f.ctype.startswith("tpm_"):
                visit(f.ctype)
        order.append(name)

    for name in wanted:
        visit(name)
    return [{"struct": n, "lines": [line for f in abi.struct(n).fields for line in _field_lines(f)]} for n in order]


def entry_points(functions=abi.FUNCTIONS) -> dict:
    """The data of templates/proof/tpm_proof.c.j2."""
    target = [fn for fn in functions if abi.runs_on_target(fn)]
    states = prepared_states(target)
    entries = []
    for fn in target:
        decls, call = _declare_inputs(fn, None)
        prepared = []
        for a in fn.args:
            if a.ctype.startswith("tpm_") and a.direction == "inout":
                prepared.append({"struct": a.ctype, "name": a.name})
                decls = [d for d in decls if not d.startswith(f"{a.ctype} {a.name}")]
        entries.append({"name": "tpm_proof_" + fn.name[len("tpm_"):], "function": fn.name,
                        "prepared": prepared, "lines": decls, "call": f"status = {fn.name}({', '.join(call)});",
                        "assertions": _assertions(fn), "splits": list(SPLITS.get(fn.name, ()))})
    return {"message_bytes": MESSAGE_BYTES, "inputs": input_structs(target), "states": states, "entries": entries}
