"""The package's exceptions, and the exit code each maps to on the command line.

    AvalancheError
      InputError  (exit 2): a bad config key, mesh, file or argument; the message names it
      SolveError  (exit 1): a computation that did not succeed (Newton, a linear solve, a
                  collapsed time step, no soliton); the message says why and what was saved
"""
from __future__ import annotations


class AvalancheError(Exception):
    """Base of every error the package raises on purpose."""

    exit_code = 1


class InputError(AvalancheError, ValueError):
    """Bad input; the message names the key, argument or file."""

    exit_code = 2


class ConfigError(InputError):
    """A config section, key or value is wrong; the message names ``section.key``."""


class SolveError(AvalancheError, RuntimeError):
    """A computation failed; nothing is returned silently wrong."""


def interrupted(exc: BaseException) -> bool:
    """Whether exc is a stop (Ctrl-C, SIGTERM: KeyboardInterrupt), also when the signal arrived
    inside a compiled kernel, whose dispatcher then raises a SystemError caused by it."""
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False
