"""Errors raised by tpmgen.vision; the command line turns them into exit code 2."""

from __future__ import annotations

from tpmgen.errors import InputError, TpmError


class VisionError(TpmError):
    """Something in the vision pipeline a user can act on (unreadable image, no grid, ...)."""


class VisionInputError(VisionError, InputError):
    """An argument to a vision function is not acceptable (shape, range, format)."""


class GridNotFoundError(VisionError):
    """The calibration dot grid was not found in an image."""
