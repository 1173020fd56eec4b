"""The package's exceptions, and the exit code each maps to on the command line.

    AvalancheError
      InputError  (exit 2): a bad config key, mesh, file or argument; the message names it
        ConfigError, ArgumentError (a library call's argument, by name)
      SolveError  (exit 1): a computation that did not succeed (Newton, a linear solve, a
                  collapsed time step, no soliton); the message says why and what was saved
"""
from __future__ import annotations

import os

from . import ranks


class AvalancheError(Exception):
    """Base of every error the package raises on purpose."""

    exit_code = 1

    def render(self, name_of) -> str:
        """The message, with the arguments it names given by ``name_of(name)`` (``Named``)."""
        return str(self)


class Named:
    """An error whose message names arguments as ``{name}`` fields of ``template``: str() gives the
    Python names (``dx``, ``overwrite``, ``restart``); ``render(flag)`` lets the command line give its
    flags instead. ``argument``: the first name, the one at fault."""

    def __init__(self, template: str, /, *names: str, **values):
        self.template, self.names, self.values = template, names, values
        self.argument = names[0] if names else ""
        super().__init__(self.render(lambda name: name))  # type: ignore[call-arg]  # the Exception it is mixed into

    def render(self, name_of) -> str:
        return self.template.format(**{n: name_of(n) for n in self.names}, **self.values)

    def __reduce__(self):  # pickled (a sweep's worker) with its fields, not its message
        return _named, (type(self), self.template, self.names, self.values)


def _named(cls, template, names, values):
    return cls(template, *names, **values)


class InputError(AvalancheError, ValueError):
    """Bad input; the message names the key, argument or file."""

    exit_code = 2


class ConfigError(InputError):
    """A config section, key or value is wrong; the message names ``section.key``."""



class ArgumentError(Named, InputError):
    """A bad argument of a library call, named (``Named``)."""


class SolveError(AvalancheError, RuntimeError):
    """A computation failed; nothing is returned silently wrong."""


def interrupted(exc: BaseException | None) -> bool:
    """Whether exc is a stop (Ctrl-C, SIGTERM: KeyboardInterrupt), also when the signal arrived
    inside a compiled kernel, whose dispatcher then raises a SystemError caused by it."""
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


# A stop (SIGINT, SIGTERM) raises KeyboardInterrupt where the program is. Inside a numba kernel
# or between two updates of a run's bookkeeping that is a bad place, so a run marks its loop
# cooperative: there the first signal is only noted, and the loop raises it at its next
# consistent point (check_stop, after each accepted step). A second signal stops at once.
_cooperative = 0
_requested: str | None = None


def request_stop(name: str) -> None:
    """The signal handler's part: note the stop inside a cooperative region, else stop now."""
    global _requested
    if _cooperative and _requested is None:
        _requested = name
        return
    _requested = None
    raise KeyboardInterrupt(name)


_stop_file: str | None = None  # a file whose appearance is a stop (a sweep tells its members so)


def watch_stop_file(path: str | None) -> None:
    """From now on ``check_stop`` also stops when ``path`` exists (None: no file is watched)."""
    global _stop_file
    _stop_file = path


def check_stop() -> None:
    """Raise a noted stop (KeyboardInterrupt) here, or the stop that the watched file asks for.
    Under MPI a stop that reached any rank stops them all here (one reduction)."""
    global _requested
    reason, _requested = _requested, None
    if reason is None and _stop_file is not None and os.path.exists(_stop_file):
        reason = f"stop requested ({_stop_file})"
    if ranks.any_rank(reason is not None):
        raise KeyboardInterrupt(reason or "stopped on another MPI rank")


class cooperative_stop:
    """``with cooperative_stop():`` a signal inside waits for the next ``check_stop()``. One still
    pending at the end stays noted: the next check (say, the next run of a sweep) raises it."""

    def __enter__(self):
        global _cooperative
        _cooperative += 1
        return self

    def __exit__(self, *exc):
        global _cooperative
        _cooperative -= 1
        return False
