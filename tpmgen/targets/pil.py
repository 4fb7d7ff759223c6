"""Processor-in-the-loop: the firmware running on a target behind the host binding.

A generic vector runner (templates/pil/tpm_vector_runner.c.j2), rendered from the ABI
table, executes one firmware call per request read from stdin and writes the status and
outputs to stdout. On the host and under qemu-arm these are pipes; on the bare-metal
Cortex-M4F they are the semihosting console, which QEMU maps to its own stdin/stdout.

Wire format (all little-endian, native sizes of the target: tpm_real is 4 or 8 bytes):
  runner greeting:  "TPMR", u32 protocol, u32 sizeof(tpm_real), tpm_real 1.5, u32 functions,
                    u32 max_n, 16 bytes ABI signature, 64 bytes TPM_SPEC_HASH
  request:          u32 function index (0xFFFFFFFF ends the session), then
                    1. every scalar input passed by value, in argument order;
                    2. every struct argument (its fields in declaration order, nested structs
                       inline) and every array/pointer input, in argument order
  reply:            i32 status, then every out/inout argument (structs as above), in order
Dimensions that name an argument (lower case, e.g. ``n``) come from step 1, so the runner
knows every size before it reads an array.

``TargetFirmware`` is a ``tpmgen.firmware.Firmware`` whose ``call`` goes to the runner, so
every method of the binding (and ``verify_host``) runs unchanged on the target. It also
calls the host library on the same inputs and records how far the two agree.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import select
import struct as pystruct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tpmgen.codegen import abi
from tpmgen.codegen.runner import abi_signature, is_dim_name, is_struct, plan, _plain_functions, _plain_structs, PROTOCOL
from tpmgen.errors import TpmError, ToolchainError
from tpmgen.targets.agreement_terms import SCALED_SUMS, term_scale
from tpmgen.firmware import Firmware

QUIT = 0xFFFFFFFF
MAGIC = b"TPMR"
INT_FORMATS = {"u64": "<Q", "i32": "<i", "u32": "<I", "u8": "<B"}
INT_DTYPES = {"u64": np.uint64, "i32": np.int32, "u32": np.uint32, "u8": np.uint8}


class TargetError(TpmError):
    """The vector runner on a target misbehaved (crashed, timed out, spoke a different ABI)."""


# ---------------------------------------------------------------- struct <-> wire bytes
def _struct_def(name: str) -> abi.Struct:
    for st in abi.STRUCTS:
        if st.name == name:
            return st
    raise TpmError(f"pil: unknown struct {name!r}")


def _flat_elements(arr):
    """The elements of a (nested) ctypes array of structs, in C order."""
    if isinstance(arr, ctypes.Array):
        for item in arr:
            yield from _flat_elements(item)
    else:
        yield arr


def struct_to_wire(inst) -> bytes:
    st = _struct_def(type(inst).__name__)
    parts = []
    base = ctypes.addressof(inst)
    for f in st.fields:
        if is_struct(f.ctype):
            for sub in _flat_elements(getattr(inst, f.name)):
                parts.append(struct_to_wire(sub))
        else:
            desc = getattr(type(inst), f.name)
            parts.append(ctypes.string_at(base + desc.offset, desc.size))
    return b"".join(parts)


def struct_from_wire(inst, data: bytes, pos: int = 0) -> int:
    """Writes wire bytes into a ctypes struct instance; returns the position after it."""
    st = _struct_def(type(inst).__name__)
    base = ctypes.addressof(inst)
    for f in st.fields:
        if is_struct(f.ctype):
            for sub in _flat_elements(getattr(inst, f.name)):
                pos = struct_from_wire(sub, data, pos)
        else:
            desc = getattr(type(inst), f.name)
            chunk = data[pos:pos + desc.size]
            if len(chunk) != desc.size:
                raise TargetError(f"short struct reply for {st.name}.{f.name}")
            ctypes.memmove(base + desc.offset, chunk, desc.size)
            pos += desc.size
    return pos


def struct_wire_size(struct_cls) -> int:
    return len(struct_to_wire(struct_cls()))


# ---------------------------------------------------------------- the runner process
@dataclass
class Greeting:
    real_size: int
    functions: int
    max_n: int
    abi_signature: str
    spec_hash: str


class RunnerProcess:
    """One runner process and its pipes; every read has a deadline so a hung emulator fails."""

    def __init__(self, argv: list[str], timeout_s: float = 120.0, env: dict | None = None):
        self.argv = list(argv)
        self.timeout_s = timeout_s
        self._stderr = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=self._stderr, bufsize=0, env=env)
        except OSError as exc:
            raise ToolchainError(f"cannot start {self.argv[0]}: {exc}") from None
        self.calls = 0

    def send(self, data: bytes) -> None:
        try:
            self.proc.stdin.write(data)
        except (BrokenPipeError, OSError):
            self._fail("the runner stopped reading")

    def recv(self, n: int) -> bytes:
        fd = self.proc.stdout.fileno()
        chunks, got = [], 0
        deadline = time.monotonic() + self.timeout_s
        while got < n:
            left = deadline - time.monotonic()
            if left <= 0:
                self._fail(f"no reply within {self.timeout_s:.0f} s")
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                continue
            chunk = os.read(fd, n - got)
            if not chunk:
                self._fail("the runner closed its output")
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def stderr_text(self) -> str:
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace").strip()

    def _fail(self, what: str):
        try:
            self.proc.kill()
            self.proc.wait(timeout=10)
        except Exception:  # noqa: BLE001 - already failing; report what we know
            pass
        raise TargetError(f"{' '.join(self.argv)}: {what} (exit code {self.proc.returncode}, "
                          f"after {self.calls} calls); stderr: {self.stderr_text()[-2000:] or '(empty)'}")

    def close(self) -> int:
        if self.proc.stdout.closed:
            return self.proc.returncode
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(pystruct.pack("<I", QUIT))
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=self.timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self._stderr.close()
        return self.proc.returncode


def read_greeting(runner: RunnerProcess) -> Greeting:
    head = runner.recv(12)
    if head[:4] != MAGIC:
        runner._fail(f"not a tpmgen vector runner (greeting {head[:4]!r})")
    protocol, real_size = pystruct.unpack("<II", head[4:12])
    if protocol != PROTOCOL:
        runner._fail(f"runner protocol {protocol}, expected {PROTOCOL}")
    if real_size not in (4, 8):
        runner._fail(f"sizeof(tpm_real) = {real_size}")
    probe = runner.recv(real_size)
    value = np.frombuffer(probe, dtype="<f8" if real_size == 8 else "<f4")[0]
    if value != 1.5:
        runner._fail(f"the target's tpm_real is not little-endian IEEE 754 (1.5 arrived as {probe.hex()})")
    functions, max_n = pystruct.unpack("<II", runner.recv(8))
    signature = runner.recv(16).decode("ascii", "replace")
    spec_hash = runner.recv(64).decode("ascii", "replace")
    return Greeting(real_size, functions, max_n, signature, spec_hash)


# ---------------------------------------------------------------- agreement with the host build
def ordered_ints(values: np.ndarray) -> np.ndarray:
    """IEEE values mapped to integers whose difference counts the representable numbers between."""
    values = np.asarray(values)
    bits = values.view(np.int64 if values.dtype == np.float64 else np.int32).astype(np.int64)
    top = np.int64(-(2**63)) if values.dtype == np.float64 else np.int64(-(2**31))
    return np.where(bits < 0, top - bits, bits)


def ulp_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    b = np.asarray(b)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    # Python ints: the difference of two 64-bit ordered values can exceed int64.
    ia, ib = ordered_ints(a).tolist(), ordered_ints(b).tolist()
    dist = np.array([abs(x - y) for x, y in zip(np.ravel(ia), np.ravel(ib))], dtype=float).reshape(a.shape)
    return np.where(same, 0.0, dist)


@dataclass
class Agreement:
    """Target against host, one output of one function, accumulated over calls."""
    name: str
    calls: int = 0
    values: int = 0
    identical: int = 0
    status_mismatches: int = 0
    max_abs: float = 0.0
    max_rel: float = 0.0
    max_ulp: float = 0.0
    # |target - host| over the largest |host| of the same output in the same call: a value
    # that cancels to near zero (a velocity at a segment's end) carries the rounding of the
    # terms it cancelled, which is small against them though not against itself.
    max_rel_to_output: float = 0.0
    # |target - host| over the output's terms (agreement_terms.SCALED_SUMS), for an output
    # that is a scaled sum of others of the same call; None for the other outputs.
    max_rel_to_terms: float | None = None

    def add(self, host: np.ndarray, target: np.ndarray, term_scale: float | None = None) -> None:
        host = np.atleast_1d(host)
        target = np.atleast_1d(target)
        self.calls += 1
        self.values += host.size
        if host.shape == target.shape and np.array_equal(host, target):
            self.identical += host.size       # the common case, without the NaN-aware arithmetic
            return
        if host.dtype.kind == "f":
            diff = np.abs(target.astype(float) - host.astype(float))
            diff = np.where(np.isnan(diff) & np.isnan(host) & np.isnan(target), 0.0, diff)
            same = (host == target) | (np.isnan(host) & np.isnan(target))
            self.identical += int(np.count_nonzero(same))
            if not np.all(same):
                scale = np.maximum(np.abs(host.astype(float)), np.abs(target.astype(float)))
                rel = np.where(same, 0.0, diff / np.where(scale > 0, scale, 1.0))
                self.max_abs = max(self.max_abs, float(np.nanmax(np.where(same, 0.0, diff))))
                self.max_rel = max(self.max_rel, float(np.nanmax(rel)))
                self.max_ulp = max(self.max_ulp, float(np.max(ulp_distance(host, target))))
                output_scale = float(np.nanmax(np.abs(host.astype(float)))) if host.size else 0.0
                if output_scale > 0:
                    self.max_rel_to_output = max(self.max_rel_to_output,
                                                 float(np.nanmax(np.where(same, 0.0, diff))) / output_scale)
                else:
                    self.max_rel_to_output = float("inf")
                if term_scale is not None:
                    worst = float(np.nanmax(np.where(same, 0.0, diff)))
                    self.max_rel_to_terms = max(self.max_rel_to_terms or 0.0,
                                                worst / term_scale if term_scale > 0 else float("inf"))
        else:
            same = host == target
            self.identical += int(np.count_nonzero(same))
            if not np.all(same):
                self.max_abs = max(self.max_abs, float(np.max(np.abs(host.astype(float) - target.astype(float)))))
                self.max_rel = self.max_ulp = self.max_rel_to_output = float("inf")   # integers must be equal

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def compared_arrays(inst, dtype_of) -> dict[str, np.ndarray]:
    """struct_arrays without the struct's scratch fields (abi.SCRATCH_FIELDS): what a call
    leaves there is no output, so the agreement with the host does not judge it."""
    scratch = abi.SCRATCH_FIELDS.get(type(inst).__name__, frozenset())
    return {name: arr for name, arr in struct_arrays(inst, dtype_of).items()
            if name.split(".")[0].split("[")[0] not in scratch}


def struct_arrays(inst, dtype_of) -> dict[str, np.ndarray]:
    """Every scalar-typed field of a ctypes struct (nested ones flattened as a.b), as numpy arrays
    of the field's C type (``dtype_of(ctype)``)."""
    st = _struct_def(type(inst).__name__)
    out = {}
    for f in st.fields:
        if is_struct(f.ctype):
            for k, sub in enumerate(_flat_elements(getattr(inst, f.name))):
                suffix = f"[{k}]" if f.shape else ""
                for name, arr in struct_arrays(sub, dtype_of).items():
                    out[f"{f.name}{suffix}.{name}"] = arr
        else:
            value = getattr(inst, f.name)
            raw = np.ctypeslib.as_array(value) if isinstance(value, ctypes.Array) else value
            out[f.name] = np.array(raw, dtype=dtype_of(f.ctype))
    return out


# ---------------------------------------------------------------- the binding
class TargetFirmware(Firmware):
    """The firmware on a target, through the runner, with the host build called alongside."""

    def __init__(self, host_library: Path, precision: str, macros: dict[str, int], runner_argv: list[str],
                 expect_spec_hash: str, timeout_s: float = 120.0, compare_host: bool = True):
        super().__init__(host_library, precision, macros)
        self.runner = RunnerProcess(runner_argv, timeout_s)
        try:
            g = read_greeting(self.runner)
            expected_sig = abi_signature(_plain_functions(), _plain_structs())
            real_size = 8 if precision == "double" else 4
            if g.real_size != real_size:
                self.runner._fail(f"runner is {g.real_size * 8}-bit, expected {precision}")
            if g.abi_signature != expected_sig or g.functions != len(abi.FUNCTIONS):
                self.runner._fail(f"runner ABI {g.abi_signature} ({g.functions} functions) differs from "
                                  f"tpmgen's {expected_sig} ({len(abi.FUNCTIONS)}): regenerate with `tpmgen generate`")
            if g.spec_hash != expect_spec_hash:
                self.runner._fail(f"runner built from specification {g.spec_hash[:16]}, the host build is "
                                  f"{expect_spec_hash[:16]}")
        except BaseException:
            self.runner.close()
            raise
        self.greeting = g
        self.compare_host = compare_host
        self.agreement: dict[str, Agreement] = {}
        self._index = {f.name: i for i, f in enumerate(abi.FUNCTIONS)}
        self._plans: dict[str, dict] = {}            # each function's wire plan
        self._field_sizes: dict[str, list] = {}      # each struct's flattened fields and sizes
        self.target_seconds = 0.0

    # context manager: the runner process is closed on exit
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> int:
        return self.runner.close()

    # ---------------------------------------------------------------- wire encoding
    def _dims(self, a: abi.Arg, by_name: dict) -> tuple[int, ...]:
        out = []
        for d in a.shape:
            if is_dim_name(d):
                n = int(by_name[d])
                if not 0 <= n <= self.greeting.max_n:
                    raise TpmError(f"{a.name}: {d} = {n} exceeds the runner's capacity "
                                   f"TPM_RUNNER_MAX_N = {self.greeting.max_n}")
                out.append(n)
            else:
                out.append(self.macros[d] if isinstance(d, str) else int(d))
        return tuple(out)

    def _scalar_bytes(self, a: abi.Arg, v) -> bytes:
        if a.ctype == "real":
            return np.asarray(v, dtype=self._dtype("real")).tobytes()
        if a.ctype in INT_FORMATS:
            return pystruct.pack(INT_FORMATS[a.ctype], int(v))
        raise TpmError(f"pil: argument {a.name} has type {a.ctype!r}, which the runner cannot carry")

    def _dtype(self, ctype: str):
        if ctype == "real":
            return np.dtype("<f8") if self.precision == "double" else np.dtype("<f4")
        if ctype in INT_DTYPES:
            return np.dtype(INT_DTYPES[ctype]).newbyteorder("<")
        raise TpmError(f"pil: type {ctype!r} cannot be carried by the runner")

    def call(self, name: str, *values):
        fn, _ = self.functions[name]
        padded = values + (None,) * (len(fn.args) - len(values))
        args = dict(zip((a.name for a in fn.args), padded))
        pl = self._plans.get(name)
        if pl is None:
            pl = self._plans[name] = plan({"args": [dataclasses.asdict(a) for a in fn.args]})
        by_name = {a.name: a for a in fn.args}

        request = [pystruct.pack("<I", self._index[name])]
        for a in pl["scalars_in"]:
            request.append(self._scalar_bytes(by_name[a["name"]], args[a["name"]]))
        for ad in pl["blobs_in"]:
            a = by_name[ad["name"]]
            v = args[a.name]
            if is_struct(a.ctype):
                if v is None:
                    raise TypeError(f"{name}: struct argument {a.name} needed")
                request.append(struct_to_wire(v))
                continue
            dims = self._dims(a, args)
            size = int(np.prod(dims)) if dims else 1
            arr = np.zeros(size, dtype=self._dtype(a.ctype)) if v is None else \
                np.ascontiguousarray(v, dtype=self._dtype(a.ctype)).reshape(-1)
            if arr.size != size:
                raise TpmError(f"{name}: {a.name} needs {size} values, got {arr.size}")
            request.append(arr.tobytes())

        # Reply layout, known before the call.
        out_specs = []
        reply_size = 4
        for ad in pl["outputs"]:
            a = by_name[ad["name"]]
            if is_struct(a.ctype):
                n = struct_wire_size(self.structs[a.ctype])
                out_specs.append((a, None, n))
            else:
                dims = self._dims(a, args) if a.shape else ()
                n = (int(np.prod(dims)) if dims else 1) * self._dtype(a.ctype).itemsize
                out_specs.append((a, dims, n))
            reply_size += n

        pre = {a.name: struct_to_wire(args[a.name]) for a in fn.args if is_struct(a.ctype)} if self.compare_host else {}
        t0 = time.perf_counter()
        self.runner.send(b"".join(request))
        reply = self.runner.recv(reply_size)
        self.target_seconds += time.perf_counter() - t0
        self.runner.calls += 1
        status = pystruct.unpack("<i", reply[:4])[0]
        pos = 4
        target_outputs, target_structs = [], {}
        for a, dims, n in out_specs:
            chunk = reply[pos:pos + n]
            pos += n
            if dims is None:
                target_structs[a.name] = chunk
                continue
            arr = np.frombuffer(chunk, dtype=self._dtype(a.ctype))
            target_outputs.append((a, dims, arr))

        if self.compare_host:
            self._compare_with_host(name, fn, args, pre, status, target_outputs, target_structs)

        for a in fn.args:
            if a.name in target_structs:
                struct_from_wire(args[a.name], target_structs[a.name])
        results = []
        for a, dims, arr in target_outputs:
            if a.ctype == "real":
                results.append(arr.reshape(dims).astype(float) if a.shape else float(arr[0]))
            else:
                results.append(arr.reshape(dims).copy() if a.shape else int(arr[0]))
        return status, results

    def _compare_with_host(self, name, fn, args, pre, status, target_outputs, target_structs):
        # The host runs on copies of the same inputs and struct states.
        host_args = []
        host_structs = {}
        for a in fn.args:
            v = args[a.name]
            if is_struct(a.ctype):
                inst = self.structs[a.ctype]()
                struct_from_wire(inst, pre[a.name])
                host_structs[a.name] = inst
                host_args.append(inst)
            else:
                host_args.append(v.copy() if isinstance(v, np.ndarray) else v)
        while host_args and host_args[-1] is None:
            host_args.pop()
        host_status, host_results = super().call(name, *host_args)
        key = f"{name}.status"
        agg = self.agreement.setdefault(key, Agreement(key))
        agg.add(np.array([host_status]), np.array([status]))
        if host_status != status:
            agg.status_mismatches += 1
            return
        host_iter = iter(host_results)
        for a, dims, arr in target_outputs:
            host_value = next(host_iter)
            key = f"{name}.{a.name}"
            agg = self.agreement.setdefault(key, Agreement(key))
            agg.add(np.asarray(host_value, dtype=self._dtype(a.ctype).type).reshape(-1), arr.copy())
        for a in fn.args:
            if a.name not in target_structs:
                continue
            layout = self._field_sizes.get(a.ctype)
            if layout is not None and struct_to_wire(host_structs[a.name]) == target_structs[a.name]:
                # Byte-identical states: every field agrees (what add() would count, faster).
                for field_name, size in layout:
                    key = f"{name}.{a.name}.{field_name}"
                    agg = self.agreement.setdefault(key, Agreement(key))
                    agg.calls += 1
                    agg.values += size
                    agg.identical += size
                continue
            tgt = self.structs[a.ctype]()
            struct_from_wire(tgt, target_structs[a.name])
            host_fields = compared_arrays(host_structs[a.name], self._dtype)
            self._field_sizes[a.ctype] = [(f, int(np.atleast_1d(v).size)) for f, v in host_fields.items()]
            tgt_fields = compared_arrays(tgt, self._dtype)
            sums = SCALED_SUMS.get(name, {}).get(a.name, {})
            for field_name, host_arr in host_fields.items():
                key = f"{name}.{a.name}.{field_name}"
                agg = self.agreement.setdefault(key, Agreement(key))
                scale = term_scale(host_fields, tgt_fields, *sums[field_name]) if field_name in sums else None
                agg.add(host_arr.reshape(-1), tgt_fields[field_name].reshape(-1), scale)

    def agreement_report(self) -> list[dict]:
        return [self.agreement[k].as_dict() for k in sorted(self.agreement)]


def little_endian_host() -> None:
    if sys.byteorder != "little":
        raise TpmError("processor-in-the-loop needs a little-endian host (the wire carries native bytes)")
