"""A user's own rig, start to finish, through the command line only (its entry point,
tpmgen.cli.main, in the test's process): `rig init` -> edit ->
`rig check` (which warns that the gains are for another plant) -> `gains derive --in-place`
-> `rig check` (no warning) -> `generate` -> `build` for the host, the cRIO and the
Cortex-M4F -> `verify` of every public function on the three targets (the generated folder
by `--source`) -> `simulate` with the paper's law and with the smooth law on the derived
gains, tracking and chatter checked. One module fixture runs the steps up to `generate`
(one rendering: `generate` seeds the cache the --rig commands read); each target's build
and verify, and each simulation, is a test of its own. The
rig resembles no shipped one: a 32 mm bore (the shipped rigs: 25 mm), a 400 mm stroke (500
mm), 3.5 kg moving mass (3 kg), and 5 Gaussian rules at uneven centres with per-rule widths
(7 evenly spaced triangular rules of one width)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from tpmgen.cli import main
from tpmgen.codegen import abi
from tpmgen.targets import toolchains

PUBLIC = {fn.name for fn in abi.FUNCTIONS}
EDITS = {"name": '"bore32-stroke400-gauss5-uneven"', "bore_m": "0.032", "stroke_m": "0.40", "moving_mass_kg": "3.5",
         "rules": "5", "membership": '"gaussian"', "upper_width": "0.3", "lower_width": "0.2",
         "centres": "[-1.0, -0.45, 0.1, 0.5, 1.0]", "upper_width_factors": "[1.2, 0.9, 1.0, 0.85, 1.3]",
         "lower_width_factors": "[1.2, 0.9, 1.0, 0.85, 1.3]"}
# A square of 160 mm at z = -0.62 m, out and back from home: inside the 400 mm stroke (the
# built-in square, 300 mm wide, is refused for this rig: it needs 452 mm of stroke).
PATH = """start = [0.0, 0.0, -0.666]
[[segment]]
to = [-0.08, 0.08, -0.62]
duration_s = 2.0
[[segment]]
to = [0.08, 0.08, -0.62]
duration_s = 1.5
[[segment]]
to = [0.08, -0.08, -0.62]
duration_s = 1.5
[[segment]]
to = [-0.08, -0.08, -0.62]
duration_s = 1.5
[[segment]]
to = [-0.08, 0.08, -0.62]
duration_s = 1.5
[[segment]]
to = [0.0, 0.0, -0.666]
duration_s = 2.0
"""


def tpmgen(*args, cwd, expect=0):
    """One command through the command line's entry point, in this process (the commands then
    share the rig's symbolic setup, which a process of its own per command builds again):
    the same argument parsing, JSON output, messages and exit code as the console script."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    previous = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:        # argparse's usage errors
                code = exc.code
    finally:
        os.chdir(previous)
    proc = SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())
    assert expect is None or code == expect, f"tpmgen {' '.join(args)}: exit {code}\n{proc.stderr[-3000:]}"
    return proc, time.perf_counter() - t0


def edit(text: str, key: str, value: str) -> str:
    new, n = re.subn(rf"^{key} = [^#\n]*", f"{key} = {value}   ", text, count=1, flags=re.M)
    assert n == 1, key
    return new


TIMES: dict[str, float] = {}


def run(*args, cwd, name=None, expect=0):
    proc, wall = tpmgen(*args, cwd=cwd, expect=expect)
    TIMES[name or " ".join(args[:1])] = round(wall, 1)
    return proc


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    """rig init -> edit -> rig check -> gains derive --in-place -> rig check -> generate."""
    for target in ("crio", "cortex-m4f"):
        reason = toolchains.unavailable(target, run=True)
        if reason:
            pytest.skip(reason)
    d = tmp_path_factory.mktemp("own_rig")
    rig = d / "rig.toml"
    run("rig", "init", "--from", "ideal", "--out", str(rig), cwd=d, name="init")
    text = rig.read_text()
    for key, value in EDITS.items():
        text = edit(text, key, value)
    rig.write_text(text)
    check_edited = run("rig", "check", str(rig), cwd=d, name="check")
    run("gains", "derive", "--rig", str(rig), "--in-place", cwd=d, name="gains derive")
    check_derived = run("rig", "check", str(rig), cwd=d, name="check derived")
    gen = d / "gen"
    run("generate", "--rig", str(rig), "--out", str(gen), cwd=d, name="generate")
    (d / "path.toml").write_text(PATH)
    yield SimpleNamespace(dir=d, rig=rig, gen=gen, check_edited=check_edited, check_derived=check_derived)
    print("own rig end to end, wall seconds:", json.dumps(TIMES))


@pytest.mark.slow
@pytest.mark.toolchain
def test_own_rig_init_check_derive_generate(own):
    assert "ok" in own.check_edited.stdout
    # The gains rig init wrote are the ideal rig's: rig check says so, naming an edited key.
    stderr = own.check_edited.stderr
    assert stderr.startswith("tpmgen: warning:") and "pneumatics.bore_m" in stderr, stderr
    assert "ok" in own.check_derived.stdout and own.check_derived.stderr == "", own.check_derived.stderr
    assert "derived: tpmgen gains derive --method similarity" in own.rig.read_text()
    header = (own.gen / "double" / "tpm.h").read_text()
    assert re.search(r"#define TPM_N_RULES 5\b", header)
    # generate put the same rendering where the commands taking --rig look for it (simulate).
    from tpmgen import config
    from tpmgen.firmware import _generator_fingerprint
    from tpmgen.hostbuild import cache_root

    cached = cache_root() / "generated" / f"{config.load_rig(own.rig).hash[:16]}-{_generator_fingerprint()}"
    assert (cached / "float" / "tpm.h").read_text() == (own.gen / "float" / "tpm.h").read_text()


def _verified(summary, target, precision):
    """Every signal passes against the reference, every public function has one, and every
    output agrees with the host build call by call (cross targets)."""
    failing = [s for s in summary["signals"] if not s["passed"]]
    assert not failing, (target, precision, failing)
    assert summary["unverified_functions"] == [] and {s["function"] for s in summary["signals"]} == PUBLIC
    disagreeing = [a for a in summary.get("host_agreement", []) if not a["passed"]]
    assert not disagreeing, (target, precision, disagreeing)
    assert summary["passed"] is True


# The host builds both precisions and verifies both; the cRIO its double build (the
# precision the cRIO firmware runs); the Cortex-M4F its float build (single-precision FPU).
BUILDS = {"host": ("both", ("double", "float")), "crio": ("double", ("double",)),
          "cortex-m4f": ("float", ("float",))}


@pytest.mark.slow
@pytest.mark.toolchain
@pytest.mark.parametrize("target", list(BUILDS))
def test_own_rig_build_and_verify(own, target):
    build_precision, verified = BUILDS[target]
    proc = run("build", "--target", target, "--precision", build_precision, "--source", str(own.gen), "--json",
               cwd=own.dir, name=f"build {target}")
    builds = json.loads(proc.stdout)["builds"]
    assert builds and all(Path(b["artifact"]).exists() for b in builds)
    precision = verified[0] if len(verified) == 1 else "both"
    proc = run("verify", "--rig", str(own.rig), "--source", str(own.gen), "--target", target,
               "--precision", precision, "--cases", "100", "--json", cwd=own.dir, name=f"verify {target}", expect=None)
    out = json.loads(proc.stdout)
    summaries = out["results"] if precision == "both" else [out]
    assert [s["precision"] for s in summaries] == list(verified)
    for summary in summaries:
        _verified(summary, target, summary["precision"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    if target == "cortex-m4f":
        # With 5 Gaussian rules u_fz = g_u (y_l + y_r) / 2 cancels (y_l near -y_r) and the
        # expf of newlib and of glibc differ in the last bit: measured 422 ulp of u_fz itself,
        # 1.8 units of rounding of its terms (bound 10, verify.TERM_BOUNDS).
        u_fz = next(a for a in out["host_agreement"] if a["name"] == "tpm_controller_step.ctrl.last.u_fz")
        assert u_fz["max_rel_to_terms"] is not None and u_fz["max_rel_to_terms"] <= 10 * 2.0**-23, u_fz


@pytest.mark.slow
@pytest.mark.toolchain
def test_own_rig_simulate_paper_law(own):
    proc = run("simulate", "path.toml", "--rig", str(own.rig), "--json", cwd=own.dir, name="simulate")
    sim = json.loads(proc.stdout)
    # Measured (firmware backend, seed 0): RMSE 0.157-0.166 mm per axis, 0.25 mm largest
    # end-effector error; no limit cycle, 0.18-0.22 V RMS above 20 Hz, no saturation. The
    # bounds leave room for the controller's and the plant's own changes without admitting a
    # loop that does not track (the twin's default rig at its gains limit-cycles at 1.1 mm
    # RMSE and 3.9 V above 20 Hz on this path).
    assert max(sim["rmse_axis_m"]) < 0.5e-3, sim["rmse_axis_m"]
    assert sim["max_ee_error_m"] < 1.5e-3, sim["max_ee_error_m"]
    chatter = sim["chatter"]
    assert not any(chatter["limit_cycle"]), chatter
    assert max(chatter["rms_above_20hz_v"]) < 0.5, chatter
    assert max(chatter["longest_saturation_s"]) < 0.1, chatter


@pytest.mark.slow
@pytest.mark.toolchain
def test_own_rig_simulate_smooth_law(own):
    # The smooth law on the derived gains. Measured (firmware backend, seed 0): RMSE
    # 0.45-0.53 mm per axis, 1.07 mm largest end-effector error; no limit cycle, 0.079 V
    # RMS above 20 Hz on the worst axis, no saturation. The
    # bounds leave twice the measured error, and a limit cycle fails (the default rig's
    # paper-law gains on the twin give 3.9 V above 20 Hz).
    proc = run("simulate", "path.toml", "--rig", str(own.rig), "--controller", "ait2fc-stfsmc-smooth", "--json",
               cwd=own.dir, name="simulate smooth")
    sim = json.loads(proc.stdout)
    assert max(sim["rmse_axis_m"]) < 1.0e-3, sim["rmse_axis_m"]
    assert sim["max_ee_error_m"] < 2.5e-3, sim["max_ee_error_m"]
    chatter = sim["chatter"]
    assert not any(chatter["limit_cycle"]), chatter
    assert max(chatter["rms_above_20hz_v"]) < 0.2, chatter
    assert max(chatter["longest_saturation_s"]) < 0.1, chatter
