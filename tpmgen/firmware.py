"""ctypes binding of the generated firmware, built for the host from ``generated_c/``.

The argument types come from the ABI table (tpmgen.codegen.abi), the same table the C
header is rendered from. Methods mirror tpmgen.reference.Reference and raise tpmgen
exceptions for the status codes the C returns.
"""

from __future__ import annotations

import functools

import ctypes
from pathlib import Path

import numpy as np

from tpmgen.codegen import abi
from tpmgen.hostbuild import compile_shared
from tpmgen.errors import InputError, SingularError, TpmError, UnreachableError

_SCALARS = {"u64": ctypes.c_uint64, "i32": ctypes.c_int32, "u32": ctypes.c_uint32, "u8": ctypes.c_uint8}


def repo_generated_dir() -> Path | None:
    """generated_c/ of a source checkout, when tpmgen runs from one."""
    candidate = Path(__file__).resolve().parents[1] / "generated_c"
    return candidate if candidate.is_dir() else None


def _shape_dims(shape, macros: dict[str, int], args: dict) -> tuple[int, ...]:
    """Sizes of a shape whose entries are numbers, TPM_ macros or (lower case) argument names."""
    out = []
    for d in shape:
        if isinstance(d, str):
            out.append(int(args[d]) if d.islower() else macros[d])
        else:
            out.append(int(d))
    return tuple(out)


class FirmwareError(TpmError):
    """The firmware returned a status other than TPM_OK."""


_STATUS_EXCEPTIONS = {
    "TPM_E_NULL": InputError, "TPM_E_NONFINITE": InputError, "TPM_E_UNREACHABLE": UnreachableError,
    "TPM_E_SINGULAR": SingularError, "TPM_E_RANGE": InputError, "TPM_E_GAINS": InputError,
}


class Firmware:
    """A loaded firmware library of one precision."""

    def __init__(self, library_path: Path, precision: str, macros: dict[str, int]):
        self.path = Path(library_path)
        self.precision = precision
        self.real = ctypes.c_double if precision == "double" else ctypes.c_float
        self.np_real = np.float64 if precision == "double" else np.float32
        self.macros = macros
        self.lib = ctypes.CDLL(str(self.path))
        self.structs = {}
        for st in abi.STRUCTS:   # in declaration order: a struct may contain earlier ones
            self.structs[st.name] = self._make_struct(st)
        self.status_names = {value: name for name, value, _ in abi.STATUS_CODES}
        self.functions = {}
        for fn in abi.FUNCTIONS:
            cfn = getattr(self.lib, fn.name)
            cfn.restype = ctypes.c_int
            cfn.argtypes = [self._arg_type(a) for a in fn.args]
            self.functions[fn.name] = (fn, cfn)

    # ---------------------------------------------------------------- loading
    @classmethod
    def load(cls, precision: str = "double", source_dir: str | Path | None = None,
             cc: str | None = None, rig=None) -> "Firmware":
        """Builds (cached by content hash) and binds the firmware of one precision.

        ``rig``: a loaded Rig or the path of a rig file (as ``Reference(rig=...)``); its
        firmware is generated into the cache by the rig's hash unless the checkout's
        generated_c/ was rendered from it. Without it, ``source_dir`` or the checkout's
        generated_c/ (the default rig)."""
        if precision not in ("double", "float"):
            raise InputError(f"precision: expected 'double' or 'float', got {precision!r}")
        if rig is not None:
            if source_dir is not None:
                raise InputError("Firmware.load: give rig or source_dir, not both")
            from tpmgen import config

            source_dir = generated_dir_for(config.as_rig(rig)) / precision
        if source_dir is None:
            root = repo_generated_dir()
            if root is None:
                root = _generate_default_into_cache()
            source_dir = root / precision
        source_dir = Path(source_dir)
        lib = compile_shared(source_dir, f"tpm_{precision}", cc=cc)
        return cls(lib, precision, _read_int_macros(source_dir / "tpm.h"))

    def _make_struct(self, st: abi.Struct):
        fields = []
        for f in st.fields:
            if f.ctype.startswith("tpm_"):
                base = self.structs[f.ctype]
            else:
                base = self.real if f.ctype == "real" else _SCALARS[f.ctype]
            for d in reversed(f.shape):
                base = base * (self.macros[d] if isinstance(d, str) else int(d))
            fields.append((f.name, base))
        return type(st.name, (ctypes.Structure,), {"_fields_": fields})

    def _arg_type(self, a: abi.Arg):
        if a.ctype.startswith("tpm_"):
            return ctypes.POINTER(self.structs[a.ctype])
        base = self.real if a.ctype == "real" else _SCALARS[a.ctype]
        if a.shape or a.direction != "in":
            return ctypes.POINTER(base)
        return base

    # ---------------------------------------------------------------- calling
    def call(self, name: str, *values):
        """Calls a firmware function by its ABI entry: scalars and arrays in (arrays of any
        ABI type: tpm_real, u8, u32, i32...), a status and the list of outputs back (arrays
        shaped as the ABI says, scalar outputs as Python numbers). Omitted trailing outputs
        are allocated; a struct argument is a ctypes instance of ``self.structs``."""
        fn, cfn = self.functions[name]
        c_args, outputs = [], []
        padded = values + (None,) * (len(fn.args) - len(values))
        by_name = {a.name: v for a, v in zip(fn.args, padded)}
        for a, v in zip(fn.args, padded):
            if a.ctype.startswith("tpm_"):
                if v is None:
                    raise TypeError(f"{name}: struct argument {a.name} needed")
                c_args.append(ctypes.byref(v))
                continue
            if a.direction == "in" and not a.shape:
                c_args.append(v)
                continue
            ctype = self.real if a.ctype == "real" else _SCALARS[a.ctype]
            dtype = self.np_real if a.ctype == "real" else np.dtype(ctype)
            dims = _shape_dims(a.shape, self.macros, by_name) if a.shape else ()
            size = int(np.prod(dims)) if dims else 1
            if a.direction == "in":
                arr = np.ascontiguousarray(v, dtype=dtype).reshape(-1)
                if arr.size != size:
                    raise InputError(f"{name}: {a.name} needs {size} values, got {arr.size}")
                if size == 0:
                    arr = np.zeros(1, dtype=dtype)   # a valid pointer for an empty input
            else:
                arr = np.zeros(size, dtype=dtype) if v is None else np.ascontiguousarray(v, dtype=dtype)
                outputs.append((a, arr, dims))
            c_args.append(arr.ctypes.data_as(ctypes.POINTER(ctype)))
        status = cfn(*c_args)
        results = []
        for a, arr, dims in outputs:
            as_python = arr.astype(float) if a.ctype == "real" else arr.astype(int)
            results.append(as_python.reshape(dims) if a.shape else as_python[0].item())
        return status, results

    def _checked(self, name: str, *values):
        status, results = self.call(name, *values)
        if status != 0:
            code = self.status_names.get(status, f"status {status}")
            exc = _STATUS_EXCEPTIONS.get(code, FirmwareError)
            raise exc(f"{name}: {code} ({dict((n, d) for n, _, d in abi.STATUS_CODES).get(code, '')})")
        return results

    # ---------------------------------------------------------------- contract API
    def ik(self, p) -> np.ndarray:
        """Platform centre p (3,) or (N, 3) in m -> piston positions (m), as
        Reference.ik; raises UnreachableError outside the workspace or the stroke."""
        return self._rows(p, lambda row: self._checked("tpm_ik", _vec(row, 3, "p"))[0], "p")

    def fk(self, q) -> np.ndarray:
        """Piston positions q (3,) or (N, 3) in m -> platform centre (m), as Reference.fk;
        raises SingularError or UnreachableError."""
        return self._rows(q, lambda row: self._checked("tpm_fk", _vec(row, 3, "q"))[0], "q")

    @staticmethod
    def _rows(value, one, name: str) -> np.ndarray:
        """``one`` applied to a vector (3,) or to each row of (N, 3), as the reference's
        vectorised kinematics takes them."""
        arr = np.asarray(value)
        if arr.ndim == 2 and arr.shape[1:] == (3,):
            return np.array([one(row) for row in arr]).reshape(arr.shape)
        return one(value)

    def ik_rates(self, p, v, a, j) -> np.ndarray:
        """Joint references (3, 4): per actuator x1 (m) and its first three rates (m/s, m/s^2,
        m/s^3) from the platform's position p (m), velocity v, acceleration a and jerk j (3,)."""
        (ref,) = self._checked("tpm_ik_rates", _vec(p, 3, "p"), _vec(v, 3, "v"), _vec(a, 3, "a"), _vec(j, 3, "j"))
        return ref

    def flow_function(self, pressure_ratio) -> float:
        """f~(pr) of eq 21 for a pressure ratio pr >= 0 (dimensionless)."""
        (f,) = self._checked("tpm_flow_function", float(pressure_ratio))
        return f

    def rpa_deriv(self, x, u) -> np.ndarray:
        """eq 20, 24 of one actuator: x = [x1 (m), x2 (m/s), Pa (Pa), Pb (Pa)], u in [-1, 1]
        (spool opening) -> [x1', x2', Pa', Pb'] in m/s, m/s^2, Pa/s, Pa/s."""
        (dx,) = self._checked("tpm_rpa_deriv", _vec(x, 4, "x"), float(u))
        return dx

    def rpa_FG(self, x, u) -> tuple[float, float]:
        """eq 29-30: F (m/s^3) and G (m/s^3 per unit opening) of x''' = F + G u at state x."""
        F, G = self._checked("tpm_rpa_FG", _vec(x, 4, "x"), float(u))
        return F, G

    def plant(self, pistons_m, seed: int = 0, params=None) -> "FirmwarePlant":
        """A C plant at rest at ``pistons_m``; ``params``: a tpm_plant_params, a rig (its plant
        parameters), or None for the rig the firmware was generated for."""
        return FirmwarePlant(self, pistons_m, seed, params)

    def plant_params(self, rig=None):
        """tpm_plant_params: the generated rig's (tpm_plant_params_default) or those of ``rig``.

        Only the parameters are taken from ``rig``: the gas (k, R), the plant step, the encoder
        and the geometry the mechanism coupling uses stay those compiled in (tpmgen.sim.loop
        checks that they agree). platform.mass_kg + payload.mass_kg > 0 couples the three
        actuators (params.m_carried)."""
        from tpmgen.model import formulas as mb

        params = self.structs["tpm_plant_params"]()
        self._checked("tpm_plant_params_default", params)
        if rig is not None:
            for name, value in mb.plant_parameter_values(rig).items():
                setattr(params, name, value)
        return params

    def stfsmc_ufs(self, k) -> float:
        """u_fs(k) of eq 45-46 (dimensionless; k is saturated to [-1, 1])."""
        (ufs,) = self._checked("tpm_stfsmc_ufs", float(k))
        return ufs

    def it2_reduce(self, lower, upper, alpha) -> tuple[float, float]:
        """Exact Karnik-Mendel type reduction (eq 40) of TPM_N_RULES rule firings ``lower`` <=
        ``upper`` with consequents ``alpha``: (y_l, y_r)."""
        m = self.macros["TPM_N_RULES"]
        a = np.asarray(alpha, dtype=float)
        if a.ndim == 1:
            a = np.column_stack([a, a])
        if a.shape != (m, 2):
            raise InputError(f"alpha: expected shape ({m}, 2) or ({m},), got {np.shape(alpha)}")
        y_l, y_r = self._checked("tpm_it2_reduce", _vec(lower, m, "lower"), _vec(upper, m, "upper"), a)
        return y_l, y_r

    def default_gains(self):
        """The rig's default gains (struct tpm_gains, SI units as the rig file's keys)."""
        g = self.structs["tpm_gains"]()
        self._checked("tpm_gains_default", g)
        return g

    def controller(self, law: str = "ait2fc-stfsmc", gains=None) -> "FirmwareController":
        """A controller of ``law`` (ait2fc-stfsmc, pid, smc) with ``gains`` (default: the
        rig's); ``.step(ref (3, 4), meas (3, 3)) -> volts (3,)``."""
        return FirmwareController(self, law, gains)

    def simulate(self, references, seed: int = 0, pistons_m=None, law: str = "ait2fc-stfsmc",
                 gains=None, plant_params=None) -> dict:
        """The whole closed loop in C (tpm_sim_run): references (N, 3, 4) -> logs of the plant
        state (N, 3, 5), measurements (N, 3, 3) and voltages (N, 3). ``plant_params`` (a
        tpm_plant_params or a rig, see plant()) sets the simulated plant only; the
        controller keeps the generated rig's model."""
        refs = np.ascontiguousarray(references, dtype=float)
        if refs.ndim != 3 or refs.shape[1:] != (3, 4) or refs.shape[0] < 1:
            raise InputError(f"references: expected shape (N, 3, 4), got {refs.shape}")
        if pistons_m is None:
            pistons_m = refs[0, :, 0]
        ctrl = self.controller(law, gains)
        plant = self.plant(pistons_m, seed, plant_params)
        n = refs.shape[0]
        state, meas, volts = self._checked("tpm_sim_run", ctrl.struct, plant.struct, refs, n)
        return {"state": state, "meas": meas, "volts": volts, "controller": ctrl, "plant": plant}


LAW_CODES = {name: value for _, value, name in abi.LAW_CODES}


class FirmwareController:
    """The C controller behind the interface of tpmgen.reference.controller.Controller."""

    def __init__(self, fw: Firmware, law: str, gains=None):
        if law not in LAW_CODES:
            raise InputError(f"law: expected one of {', '.join(LAW_CODES)}, got {law!r}")
        self.fw = fw
        self.law = law
        self.gains = fw.default_gains() if gains is None else gains
        self.struct = fw.structs["tpm_controller"]()
        self.reset()

    def reset(self) -> None:
        """Reinitialises the controller state with the gains in use."""
        self.fw._checked("tpm_controller_init", self.struct, self.gains, LAW_CODES[self.law])

    def set_gains(self, gains) -> None:
        """New gains (a tpm_gains) for the running controller, its state kept
        (tpm_controller_set_gains); invalid gains raise and change nothing."""
        self.fw._checked("tpm_controller_set_gains", self.struct, gains)
        self.gains = gains

    def step(self, ref, meas) -> np.ndarray:
        """One control period: ref (3, 4) per actuator x_d (m) and its first three rates,
        meas (3, 3) per actuator position (m), Pa and Pb (Pa) -> valve voltages (3,) in V. A fault of the supervisor returns the safe
        voltages (``fault`` names it); a NaN/infinite input or a pressure <= 0 raises
        InputError, with the fault latched too."""
        status, volts = self.step_status(ref, meas)
        if status not in ("TPM_OK", "TPM_E_FAULT"):
            exc = _STATUS_EXCEPTIONS.get(status, FirmwareError)
            raise exc(f"tpm_controller_step: {status} ({dict((n, d) for n, _, d in abi.STATUS_CODES).get(status, '')}); "
                      f"fault {self.fault_name} latched")
        return volts

    def step_status(self, ref, meas) -> tuple[str, np.ndarray]:
        """tpm_controller_step without raising: the status name and the volts."""
        ref = np.asarray(ref, dtype=float)
        meas = np.asarray(meas, dtype=float)
        if ref.shape != (3, 4) or meas.shape != (3, 3):
            raise InputError(f"ref (3, 4) and meas (3, 3) expected, got {ref.shape} and {meas.shape}")
        status, (volts,) = self.fw.call("tpm_controller_step", self.struct, ref, meas)
        return self.fw.status_names.get(status, f"status {status}"), volts

    def tick(self) -> np.ndarray | None:
        """The control timer's tick (tpm_controller_tick): None, or the safe volts when a fault
        is latched (the watchdog's included)."""
        status, (volts,) = self.fw.call("tpm_controller_tick", self.struct)
        return volts if self.fw.status_names.get(status) == "TPM_E_FAULT" else None

    def link_alive(self) -> None:
        """Command-link activity (tpm_controller_link_alive): arms and restarts the link timeout."""
        self.fw._checked("tpm_controller_link_alive", self.struct)

    @property
    def fault(self) -> int:
        """The supervisor's latched fault (TPM_FAULT_*, 0 = none); reset() clears it."""
        return int(self.struct.supervisor.fault)

    @property
    def fault_name(self) -> str:
        from tpmgen.symbolic.supervisor import FAULT_NAMES

        return FAULT_NAMES.get(self.fault, f"fault {self.fault}")

    @property
    def fault_actuator(self) -> int:
        return int(self.struct.supervisor.fault_actuator)

    @property
    def fault_step(self) -> int:
        return int(self.struct.supervisor.fault_step)

    @property
    def last(self) -> dict[str, np.ndarray]:
        """Every signal of the latest step (tpm_signals), as float arrays."""
        sig = self.struct.last
        return {name: np.ctypeslib.as_array(getattr(sig, name)).astype(float).copy()
                for name, _ in sig._fields_}

    @property
    def alpha_l(self) -> np.ndarray:
        return np.ctypeslib.as_array(self.struct.alpha_l).astype(float).copy()

    @property
    def alpha_r(self) -> np.ndarray:
        return np.ctypeslib.as_array(self.struct.alpha_r).astype(float).copy()

    @property
    def rho(self) -> np.ndarray:
        return np.ctypeslib.as_array(self.struct.rho).astype(float).copy()


class FirmwarePlant:
    """The C plant behind the same small interface as tpmgen.reference.plant.Plant."""

    def __init__(self, fw: Firmware, pistons_m, seed: int, params=None):
        self.fw = fw
        self.struct = fw.structs["tpm_plant"]()
        if params is None or not isinstance(params, fw.structs["tpm_plant_params"]):
            params = fw.plant_params(params)
        fw._checked("tpm_plant_init_params", self.struct, params, _vec(pistons_m, 3, "pistons_m"),
                    int(seed) & (2**64 - 1))

    @property
    def params(self) -> dict[str, float]:
        return {name: float(getattr(self.struct.params, name)) for name, _ in self.struct.params._fields_}

    @property
    def events(self) -> dict[str, int]:
        """Located events so far, as tpmgen.reference.plant.Plant.events."""
        return {"friction": int(self.struct.friction_events), "valve": int(self.struct.valve_events)}

    @property
    def edge_fallbacks(self) -> int:
        """Edge crossings whose Newton root regula falsi had to redo (as the reference's)."""
        return int(self.struct.edge_fallbacks)

    def step(self, volts) -> None:
        """Integrates the plant over one control period with the valve voltages (3,) in V held."""
        self.fw._checked("tpm_plant_step", self.struct, _vec(volts, 3, "volts"))

    def measure(self) -> np.ndarray:
        """The sensors now (3, 3): per actuator encoder position (m), Pa and Pb (Pa)."""
        (meas,) = self.fw._checked("tpm_plant_measure", self.struct)
        return meas

    @property
    def state(self) -> np.ndarray:
        return np.ctypeslib.as_array(self.struct.state).astype(float).copy()

    @property
    def time_s(self) -> float:
        return float(self.struct.time_s)


def _vec(value, n: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {n} numbers, got {value!r}") from None
    if arr.size != n:
        raise InputError(f"{name}: expected {n} numbers, got shape {np.shape(value)}")
    return arr


def _read_int_macros(header: Path) -> dict[str, int]:
    import re

    macros = {}
    for m in re.finditer(r"^#define (TPM_\w+) (\d+)\b", header.read_text(), re.M):
        macros[m.group(1)] = int(m.group(2))
    return macros


def generated_dir_for(rig) -> Path:
    """A generated folder for ``rig``: the checkout's generated_c/ when it was rendered from
    this rig (same TPM_RIG_HASH), else a rendering cached under the rig's hash."""
    import re

    from tpmgen.hostbuild import cache_root
    from tpmgen.codegen.render import generate

    root = repo_generated_dir()
    if root is not None and (root / "double" / "tpm.h").exists():
        m = re.search(r'#define TPM_RIG_HASH "([0-9a-f]+)"', (root / "double" / "tpm.h").read_text())
        if m and m.group(1) == rig.hash:
            return root
    out = cache_root() / "generated" / f"{rig.hash[:16]}-{_generator_fingerprint()}"

    def complete(folder: Path) -> bool:
        return (folder / "double" / "tpm.h").exists() and (folder / "float" / "tpm.h").exists()

    if complete(out):
        return out
    # Rendered aside, then renamed into place: processes that need the same rig at once (test
    # workers, parallel sweeps) each render their own and the first rename wins.
    import os
    import shutil
    import tempfile

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        generate(rig, tmp / "tree", "both")
        try:
            os.rename(tmp / "tree", out)
        except OSError:
            if not complete(out):
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def seed_generated_cache(rig, folder: Path, files: list[Path]) -> None:
    """After `generate --out folder` of both precisions: the same rendering into the cache
    that generated_dir_for serves, unless it holds one already, so that the commands taking
    --rig (verify, simulate, tune) do not render the rig again. ``files``: the files
    generate wrote (a user's own files in the folder are not copied)."""
    import os
    import shutil
    import tempfile

    from tpmgen.hostbuild import cache_root

    out = cache_root() / "generated" / f"{rig.hash[:16]}-{_generator_fingerprint()}"
    if (out / "double" / "tpm.h").exists() and (out / "float" / "tpm.h").exists():
        return
    folder = Path(folder).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for f in files:
            rel = Path(f).resolve().relative_to(folder)
            (tmp / "tree" / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(folder / rel, tmp / "tree" / rel)
        manifest = folder / ".tpmgen-manifest.json"
        if manifest.is_file():
            shutil.copy2(manifest, tmp / "tree" / manifest.name)
        try:
            os.rename(tmp / "tree", out)
        except OSError:
            pass   # another process put a rendering there first
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@functools.lru_cache(maxsize=1)
def _generator_fingerprint() -> str:
    """The package version and a digest of what renders the firmware (tpmgen's Python sources
    and the templates): a cached rendering is reused only by the generator that made it, so
    a changed template or formula in a checkout is never served from an older rendering."""
    import hashlib

    from tpmgen import __version__
    from tpmgen.codegen.render import template_dir

    digest = hashlib.sha256(__version__.encode())
    package = Path(__file__).resolve().parent
    for root, pattern in ((package, "*.py"), (template_dir(), "*.j2")):
        for path in sorted(Path(root).rglob(pattern)):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return f"{__version__}-{digest.hexdigest()[:12]}"


def _generate_default_into_cache() -> Path:
    """For an installed package without a checkout: the default rig rendered into the cache."""
    from tpmgen import config

    return generated_dir_for(config.load_rig())


# ---------------------------------------------------------------- command link and cell (pick-and-place)


class FirmwareMotion:
    """The C command link, segment queue and on-target trajectory generator (tpm_motion).

    ``submit`` returns the firmware's status name ("TPM_OK", "TPM_E_SEQUENCE", ...) instead of
    raising: a rejected command is an expected outcome of the link, not a programming error."""

    def __init__(self, fw: Firmware, p_m, epoch: int = 0):
        self.fw = fw
        self.struct = fw.structs["tpm_motion"]()
        fw._checked("tpm_motion_init", self.struct, _vec(p_m, 3, "p_m"), int(epoch))

    def submit(self, message: bytes) -> str:
        """Hands one command message (tpmgen.protocol) to the on-target decoder; returns its
        status name."""
        data = np.frombuffer(bytes(message), dtype=np.uint8)
        status, _ = self.fw.call("tpm_motion_submit", self.struct, data, len(data))
        return self.fw.status_names.get(status, f"status {status}")

    def step(self) -> tuple[np.ndarray, np.ndarray, int]:
        """One control period: Cartesian reference (4, 3), joint references (3, 4), gripper."""
        cart, ref, grip = self.fw._checked("tpm_motion_step", self.struct)
        return cart, ref, int(grip)

    def snapshot(self) -> bytes:
        """The struct's bytes: two equal snapshots mean nothing changed."""
        return ctypes.string_at(ctypes.addressof(self.struct), ctypes.sizeof(self.struct))

    def queue(self) -> list[dict]:
        """The queued segments, oldest (executing) first."""
        s = self.struct
        cap = len(s.seg_duration_s)
        out = []
        for k in range(s.count):
            i = (s.head + k) % cap
            start = np.array(s.seg_start_m[i][:], dtype=float)
            out.append({"seq": int(s.seg_seq[i]), "start_m": start,
                        "target_m": start + np.array(s.seg_delta_m[i][:], dtype=float),
                        "duration_s": float(s.seg_duration_s[i]), "gripper": int(s.seg_gripper[i])})
        return out

    @property
    def capacity(self) -> int:
        return len(self.struct.seg_duration_s)

    def __getattr__(self, name):
        # Counters and clocks of the struct: next_seq, count, accepted, rejected, completed, ...
        s = self.__dict__.get("struct")
        if s is not None and name in dict(s._fields_):
            value = getattr(s, name)
            return value if isinstance(value, (int, float)) else np.array(value[:], dtype=float)
        raise AttributeError(name)


def _decode_command(self: Firmware, message: bytes) -> tuple[str, dict | None]:
    """tpm_command_decode: the status name and, when TPM_OK, the decoded fields."""
    data = np.frombuffer(bytes(message), dtype=np.uint8)
    cmd = self.structs["tpm_command"]()
    status, _ = self.call("tpm_command_decode", data, len(data), cmd)
    name = self.status_names.get(status, f"status {status}")
    if status != 0:
        return name, None
    return name, {"epoch": int(cmd.epoch), "seq": int(cmd.seq), "kind": int(cmd.kind), "target_m": [float(v) for v in cmd.target_m],
                  "duration_s": float(cmd.duration_s), "gripper": int(cmd.gripper)}


def _segment_eval(self: Firmware, p0_m, d_m, duration_s: float, t_s: float) -> np.ndarray:
    """tpm_segment_eval: rows p, v, a, j (4, 3) at t on a quintic straight segment."""
    (cart,) = self._checked("tpm_segment_eval", _vec(p0_m, 3, "p0_m"), _vec(d_m, 3, "d_m"), float(duration_s),
                            float(t_s))
    return cart


def _motion(self: Firmware, p_m, epoch: int = 0) -> FirmwareMotion:
    """The command link and segment queue (tpm_motion), at rest at the platform centre p_m (m),
    accepting messages of link epoch ``epoch`` (u32) only."""
    return FirmwareMotion(self, p_m, epoch)


def _cell_run(self: Firmware, ctrl: FirmwareController, plant: FirmwarePlant, motion: FirmwareMotion,
              n: int) -> dict:
    """tpm_cell_run: n control periods of queue -> references -> controller -> plant, in C."""
    n = int(n)
    if n < 1:
        raise InputError(f"n: expected at least 1 control step, got {n}")
    state, meas, volts, pose, grip = self._checked("tpm_cell_run", ctrl.struct, plant.struct, motion.struct, n)
    return {"state": state, "meas": meas, "volts": volts, "pose": pose, "gripper": grip}


Firmware.decode_command = _decode_command
Firmware.segment_eval = _segment_eval
Firmware.motion = _motion
Firmware.cell_run = _cell_run
