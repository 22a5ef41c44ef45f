"""Errors a user can act on: each names the file, the field and the fix, and has its own exit code."""
from __future__ import annotations

# Exit codes of `python -m harness`: 0 all passed, 1 some case failed, then these.
EXIT_BAD_INPUT = 2
EXIT_BUILD = 3
EXIT_DEVICE = 4
EXIT_INTERRUPTED = 130


class HarnessError(Exception):
    exit_code = EXIT_BAD_INPUT


class CaseError(HarnessError):
    """A case file or field that cannot be used: malformed, unparsable, or against the theory."""

    def __init__(self, where: str, problem: str, fix: str = ""):
        self.where, self.problem, self.fix = where, problem, fix
        super().__init__(f"{where}: {problem}" + (f"; {fix}" if fix else ""))


class BuildError(HarnessError):
    """An OpenCL program that failed to compile, with the compiler's log."""
    exit_code = EXIT_BUILD


class DeviceError(HarnessError):
    """No usable OpenCL platform or device."""
    exit_code = EXIT_DEVICE
