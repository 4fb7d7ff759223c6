"""Gains derived from the rig, out of the box, on rigs the shipped ones do not resemble: for
each rig, `tpmgen rig init --from default` -> edit -> `tpmgen gains derive --out` -> `tpmgen
rig check` -> `tpmgen simulate` (firmware backend, the twin, seed 0) with the smooth law, once
with the derived gains and once with the rig file's own (the default rig's tuned) gains.
Record: bench/results/gain-derive/ (docs/controller.md, "Gains derived from the rig").

    .venv/bin/python bench/bench_gain_derive.py [OUT_DIR]
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

TPMGEN = str(Path(sys.executable).with_name("tpmgen"))
RIGS = {
    "bore32-stroke400-gauss5": {"bore_m": "0.032", "stroke_m": "0.40", "moving_mass_kg": "3.5", "rules": "5",
                                "membership": '"gaussian"', "upper_width": "0.3", "lower_width": "0.2"},
    "bore40-stroke450-tri9-lat8ms": {"bore_m": "0.040", "stroke_m": "0.45", "moving_mass_kg": "5.0",
                                     "latency_s": "0.008", "rules": "9", "upper_width": "0.3", "lower_width": "0.15"},
}
# A square of 160 mm at z = -0.62 m, out and back from home (inside both strokes).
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


def run(*args, cwd):
    proc = subprocess.run([TPMGEN, *args], capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise SystemExit(f"tpmgen {' '.join(args)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return proc.stdout


def edit(text: str, key: str, value: str) -> str:
    new, n = re.subn(rf"^{key} = [^#\n]*", f"{key} = {value}   ", text, count=1, flags=re.M)
    assert n == 1, key
    return new


def main(out_dir: str = "bench/results/gain-derive") -> None:
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "path.toml").write_text(PATH)
    results = {}
    for name, edits in RIGS.items():
        base = out / f"{name}.toml"
        if base.exists():
            base.unlink()
        run("rig", "init", "--from", "default", "--out", str(base), cwd=out)
        text = base.read_text()
        for key, value in {"name": f'"{name}"', **edits}.items():
            text = edit(text, key, value)
        base.write_text(text)
        derived = out / f"{name}-derived.toml"
        derivation = json.loads(run("gains", "derive", "--rig", str(base), "--out", str(derived), "--force", "--json",
                                    cwd=out))
        run("rig", "check", str(derived), cwd=out)
        results[name] = {"edits": edits, "derivation": derivation}
        for label, rig in (("derived", derived), ("rig-file", base)):
            t0 = time.perf_counter()
            sim = json.loads(run("simulate", "path.toml", "--rig", str(rig), "--controller", "ait2fc-stfsmc-smooth",
                                 "--json", cwd=out))
            results[name][label] = {k: sim[k] for k in ("rmse_axis_m", "max_ee_error_m", "chatter") if k in sim}
            results[name][label]["wall_s"] = round(time.perf_counter() - t0, 1)
            print(name, label, json.dumps(results[name][label]), flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(*sys.argv[1:])
