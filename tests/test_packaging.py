"""The wheel ships every subpackage, the templates and the default rig."""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_subpackage():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "tpmgen").rglob("__init__.py")}
    assert found - listed == set(), f"subpackages missing from pyproject.toml: {sorted(found - listed)}"
    assert "tpmgen._templates" in listed


@pytest.mark.slow
def test_wheel_contains_templates_and_rig(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(tmp_path), str(REPO)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (wheel,) = tmp_path.glob("tpmgen-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    templates = {(REPO / "templates").joinpath(p).relative_to(REPO / "templates").as_posix()
                 for p in (REPO / "templates").rglob("*.j2")}
    assert templates, "no templates found"
    for t in templates:
        assert f"tpmgen/_templates/{t}" in names, t
    assert "tpmgen/rigs/default.toml" in names
    assert "tpmgen/data/controller_step_driver.c" in names
