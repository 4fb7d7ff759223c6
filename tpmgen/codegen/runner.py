"""The vector runner's call plan, shared by its template (templates/pil/tpm_vector_runner.c.j2)
and the host side that speaks to it (tpmgen.targets.pil): which arguments travel in which
order, computed from the ABI table as plain data."""

from __future__ import annotations

import dataclasses
import hashlib
import json

from tpmgen.codegen import abi

PROTOCOL = 1


def is_struct(ctype: str) -> bool:
    return ctype.startswith("tpm_")


def is_dim_name(d) -> bool:
    return isinstance(d, str) and d.islower()


def by_value(a: dict) -> bool:
    """A scalar input passed by value (not a struct, no shape)."""
    return not is_struct(a["ctype"]) and not a["shape"] and a["direction"] == "in"


def plan(fn: dict) -> dict:
    """Which arguments travel in which order, for one function given as plain data."""
    args = list(fn["args"])
    return {
        "scalars_in": [a for a in args if by_value(a)],
        "blobs_in": [a for a in args if not by_value(a) and (is_struct(a["ctype"]) or a["direction"] != "out")],
        "outputs": [a for a in args if a["direction"] != "in"],
    }


def _plain_functions() -> list[dict]:
    return [{"name": f.name, "args": [dataclasses.asdict(a) for a in f.args]} for f in abi.FUNCTIONS]


def _plain_structs() -> list[dict]:
    return [{"name": s.name, "fields": [dataclasses.asdict(f) for f in s.fields]} for s in abi.STRUCTS]


def abi_signature(functions: list[dict], structs: list[dict]) -> str:
    """16 hex digits that change whenever an argument or field changes name, type, shape or order."""
    body = {
        "functions": [[f["name"], [[a["name"], a["ctype"], list(a["shape"]), a["direction"]] for a in f["args"]]]
                      for f in functions],
        "structs": [[s["name"], [[x["name"], x["ctype"], list(x["shape"])] for x in s["fields"]]] for s in structs],
    }
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def _c_scalar(ctype: str) -> str:
    return abi.c_type(ctype)


def runner_context(spec: dict) -> dict:
    """What the runner template needs, computed once here so that it matches ``plan``."""
    functions = []
    for index, fn in enumerate(spec["functions"]):
        p = plan(fn)
        args = []
        for i, a in enumerate(fn["args"]):
            var = f"a{i}_{a['name']}"
            ctype = _c_scalar(a["ctype"])
            shape = list(a["shape"])
            dims = "".join("[TPM_RUNNER_MAX_N]" if is_dim_name(d) else f"[{d}]" for d in shape)
            info = {"name": a["name"], "var": var, "struct": is_struct(a["ctype"]), "ctype": ctype,
                    "decl": f"static {ctype} {var}{dims};", "dim_arg": None}
            if shape and is_dim_name(shape[0]):
                dim_var = next(f"a{j}_{b['name']}" for j, b in enumerate(fn["args"]) if b["name"] == shape[0])
                info["dim_arg"] = dim_var
                info["size"] = f"(size_t){dim_var} * sizeof {var}[0]"
            else:
                info["size"] = f"sizeof {var}"
            info["ref"] = var if shape else f"&{var}"
            if info["struct"]:
                info["call"] = f"&{var}"
            elif not shape:
                info["call"] = var if a["direction"] == "in" else f"&{var}"
            elif a["direction"] == "in" and len(shape) > 1:
                rest = "".join(f"[{d}]" for d in shape[1:])
                info["call"] = f"(const {ctype} (*){rest}){var}"
            else:
                info["call"] = var
            args.append(info)
        by_name = {a["name"]: info for a, info in zip(fn["args"], args)}
        functions.append({
            "index": index, "name": fn["name"], "args": args,
            "scalars_in": [by_name[a["name"]] for a in p["scalars_in"]],
            "blobs_in": [by_name[a["name"]] for a in p["blobs_in"]],
            "outputs": [by_name[a["name"]] for a in p["outputs"]],
            "dim_checks": sorted({info["dim_arg"] for info in args if info["dim_arg"]}),
            "zeroed": [info for a, info in zip(fn["args"], args)
                       if not by_value(a) and not is_struct(a["ctype"]) and a["direction"] == "out"],
        })
    structs = []
    for st in spec["structs"]:
        fields = []
        for f in st["fields"]:
            nested = is_struct(f["ctype"])
            fields.append({"name": f["name"], "nested": nested, "ctype": f["ctype"], "array": bool(f["shape"])})
        structs.append({"name": st["name"], "fields": fields})
    return {"functions": functions, "structs": structs,
            "abi_signature": abi_signature(spec["functions"], spec["structs"]),
            "protocol": PROTOCOL}
