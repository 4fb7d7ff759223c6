"""Repository-wide pytest hook: with TPMGEN_NO_SKIP=1 (``make test`` sets it) a skipped test
is a failure naming its reason, so that a missing toolchain cannot pass CI silently
(scripts/install-system-deps.sh installs every tool a test needs)."""

import os

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("TPMGEN_NO_SKIP") == "1" and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped under TPMGEN_NO_SKIP=1: {reason}"
