"""The package's one error type, and its kinds.

Everything a user can act on (a bad argument, a damaged file, a gait that does not exist, an
FMU that refuses a call) is a `PvpdwError`: the CLI prints its message as one line and exits
with status 2. The kinds also derive from the built-in exception a Python caller would expect
(`InputError` is a `ValueError`, ...), so `except ValueError` keeps working.
"""
from __future__ import annotations


class PvpdwError(Exception):
    """A problem the user can act on; its message names the cause (and the file, if any)."""


class InputError(PvpdwError, ValueError):
    """A bad argument, parameter, grid or option."""


class DataError(PvpdwError, ValueError):
    """A damaged or foreign result file; the message names the file (and the line)."""


class BuildError(PvpdwError, RuntimeError):
    """The FMU or a compiled helper could not be built (missing tool, compiler error)."""


class FMUError(PvpdwError, RuntimeError):
    """The FMU refused a call; the message carries the FMU's own log message."""


class GaitNotFound(PvpdwError, RuntimeError):
    """No gait for the request: the solver did not converge, or the gait does not exist."""


class Busy(PvpdwError, RuntimeError):
    """Another process is writing the same results (a lock is held)."""
