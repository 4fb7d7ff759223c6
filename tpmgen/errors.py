"""The exceptions tpmgen raises for conditions a user can act on.

Every error a user can cause (a bad rig file, an unreachable pose, a malformed
trajectory, a missing toolchain) is a ``TpmError``; the command line turns it
into one line on stderr and exit code 2, with no traceback.
"""

from __future__ import annotations


class TpmError(Exception):
    """Base class of every tpmgen error a user can cause or act on."""


class ConfigError(TpmError):
    """A rig file, or a value in it, is invalid.

    The message names the file, the key path, the value and what was expected.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None):
        self.file = file
        self.key = key
        self.message = message
        where = ""
        if file:
            where += f"{file}: "
        if key:
            where += f"{key}: "
        super().__init__(where + message)


class InputError(TpmError):
    """An argument to a public function is not acceptable (shape, NaN, range)."""


class UnreachableError(InputError):
    """A pose is outside the manipulator's workspace or its actuators' stroke."""


class SingularError(InputError):
    """A configuration where forward kinematics is singular (S = Q1Q2 + Q2Q3 + Q1Q3 = 0)."""


class TrajectoryError(TpmError):
    """A trajectory file or path is malformed or leaves the workspace."""


class ToolchainError(TpmError):
    """A compiler, emulator or build step needed for a target is missing or failed."""


class VerificationError(TpmError):
    """Generated firmware and the reference disagree beyond the stated tolerance."""
