"""One family of exceptions. Library code raises these; only the CLI prints and picks exit codes."""
from __future__ import annotations


class AacError(Exception):
    """Base error: a one-line message plus a hint on how to fix it."""

    exit_code = 1

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return self.message if not self.hint else f"{self.message} (hint: {self.hint})"


class UsageError(AacError):
    """Bad input from the user: flags, config, names. Exit code 2."""

    exit_code = 2


class ConfigError(UsageError):
    """An invalid configuration value, file or search space."""


class DomainError(UsageError):
    """Unknown, broken or unsuitable domain / environment."""


class RunDirError(UsageError):
    """A run directory that is missing, incomplete, foreign or from a newer format."""


class EnvFault(AacError):
    """An environment misbehaved at run time (raised, returned NaN, wrong shape)."""


class DivergenceError(AacError):
    """Every member of the population diverged numerically."""


class Interrupted(AacError):
    """SIGINT/SIGTERM arrived; a checkpoint at the current step was written and the run can resume."""

    exit_code = 130


class AacWarning(UserWarning):
    """A soft problem the library reports through ``warnings`` (the CLI prints it in yellow):
    an extrapolated k, ensemble members left out, a skipped plot."""
