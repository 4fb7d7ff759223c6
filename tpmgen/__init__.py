"""tpmgen: verified embedded firmware for a pneumatic 3-DOF translational parallel manipulator.

The robot's mathematics is written once, symbolically (``tpmgen.symbolic``); the numpy
reference (``tpmgen.reference``), the generated C (``tpmgen.codegen``) and its ctypes
binding (``tpmgen.firmware``) all derive from it.
"""

from tpmgen.errors import (
    ConfigError,
    InputError,
    SingularError,
    ToolchainError,
    TpmError,
    TrajectoryError,
    UnreachableError,
    VerificationError,
)

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "InputError",
    "SingularError",
    "ToolchainError",
    "TpmError",
    "TrajectoryError",
    "UnreachableError",
    "VerificationError",
    "__version__",
]
