"""`identify fit --plot DIR`: the figures of the fit (one PNG per axis, written atomically) from a
fit's plot data, and a DIR that cannot be a folder refused with exit 2 before the fit runs.
(The figures of a real fit: tests/test_identify_pipeline.py.)"""

from __future__ import annotations

import numpy as np

from tpmgen import config
from tpmgen.identify import estimate, logs, plots


def _log_csv(path, rows=60):
    period = config.load_rig().control_period_s
    cols = ["t_s"] + [f"{c}_{i}_{u}" for i in (1, 2, 3)
                      for c, u in (("volts", "v"), ("x", "m"), ("pa", "pa"), ("pb", "pa"))]
    lines = [",".join(cols)]
    for k in range(rows):
        vals = [k * period]
        for i in range(3):
            vals += [5.0 + 0.5 * np.sin(0.2 * k + i), 0.05 + 1e-3 * k, 3.0e5 + 1e3 * k, 2.5e5 - 1e3 * k]
        lines.append(",".join(f"{v:.9g}" for v in vals))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_plots_write_one_png_per_axis_atomically(tmp_path):
    rig = config.load_rig()
    lg = logs.read(_log_csv(tmp_path / "a.csv"), rig.control_period_s)
    nodes = np.arange(10, 30)
    sim = lg.x[nodes, 0] + 2e-5
    idx = np.arange(40, 44)
    data = {"logs": [lg], "position_fit": [(lg, 0, nodes, sim)], "position_validation": [(lg, 1, nodes, sim)],
            "pressure": [(lg, 2, idx, lg.pa[idx, 2] + 500.0, lg.pb[idx, 2] - 500.0)]}
    res = estimate.FitResult({}, 0.01, 0.02, plot_data=data)
    out = plots.check_dir(tmp_path / "figs")
    paths = plots.write(res, out, rig.sensors.encoder_resolution_m)
    assert [p.name for p in paths] == plots.figure_names()
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert sorted(q.name for q in out.iterdir()) == sorted(plots.figure_names())      # no temporary left


def test_plot_dir_that_is_a_file_exits_2_before_the_fit(tmp_path, capsys):
    from tpmgen.cli import main

    log = _log_csv(tmp_path / "a.csv")
    not_dir = tmp_path / "figs"
    not_dir.write_text("a file\n")
    out = tmp_path / "identified.toml"
    rc = main(["identify", "fit", str(log), "--rig", "default", "--out", str(out), "--plot", str(not_dir)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert "\n" not in err and "Traceback" not in err and "--plot" in err and str(not_dir) in err, err
    assert not out.exists() and not_dir.read_text() == "a file\n"
    # under a file: cannot be created either
    rc = main(["identify", "fit", str(log), "--rig", "default", "--out", str(out), "--plot", str(not_dir / "sub")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "cannot create" in err and not out.exists(), err


def test_cli_defaults_are_the_fits():
    from tpmgen.identify import commands, valve

    assert commands.estimate_defaults() == (estimate.MAX_MECHANICS_SAMPLES, valve.MAX_WINDOWS)
