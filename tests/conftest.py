"""Shared fixtures: the default rig and its text. Keep this small; put test-specific
fixtures in the test files."""

import pytest

from tpmgen.config import default_rig_text, load_rig


@pytest.fixture(scope="session")
def rig():
    """The embedded default rig."""
    return load_rig()


@pytest.fixture(scope="session")
def rig_text():
    """The embedded default rig's TOML text."""
    return default_rig_text()


@pytest.fixture(scope="session")
def ideal_rig():
    """The shipped ideal rig: the paper's plant, every twin effect off."""
    return load_rig("ideal")
