"""What the commands share: flags for the library's argument names, the progress line, log lines."""
from __future__ import annotations

import logging
import math
import sys
import time
from collections import deque

from ..config.settings import GAUSS_DEGREES, MASS_MATRICES, MOBILITY_RULES, REACTION_RULES, SchemeSettings
from ..errors import InputError
from ..progress import LOGGER, duration

# The command line's flag for each argument name of a library call (the rest: --name-with-dashes)
FLAGS = {"out": "--out", "out_dir": "--out", "overwrite": "--force", "qs": "--q", "alphas": "--alpha-range",
         "h0s": "--h0-range", "ms": "--m-range", "levels": "--levels", "steps": "--levels", "name": "NAME",
         "dims": "--set",
         "scheme": "--mass-h/--mass-A/--reaction/--mobility/--gauss-degree"}


def flag(name: str) -> str:
    return FLAGS.get(name, "--" + name.replace("_", "-"))


def scheme_flags(parser, equations=("h", "A"), defaults: SchemeSettings | None = None) -> None:
    """--mass-h [--mass-A] --reaction --mobility --gauss-degree: the discretization's rules ([scheme]), defaulting
    to ``defaults`` (the 2D default scheme if None)."""
    d = defaults or SchemeSettings()
    for eq in equations:
        default = getattr(d, f"mass_{eq}")
        parser.add_argument(f"--mass-{eq}", choices=MASS_MATRICES, default=default,
                            help=f"the {eq}-equation's mass matrix (scheme.mass_{eq}; default {default})")
    parser.add_argument("--reaction", choices=REACTION_RULES, default=d.reaction,
                        help=f"the reaction's quadrature (scheme.reaction; default {d.reaction})")
    parser.add_argument("--mobility", choices=MOBILITY_RULES, default=d.mobility,
                        help=f"the mobility's quadrature (scheme.mobility; default {d.mobility})")
    parser.add_argument("--gauss-degree", type=int, choices=GAUSS_DEGREES, default=d.gauss_degree,
                        help=f"the degree of the gauss rules (scheme.gauss_degree; default {d.gauss_degree})")


def scheme_of(args, defaults: SchemeSettings | None = None) -> SchemeSettings:
    """The ``SchemeSettings`` of the flags ``scheme_flags`` added (a mass flag not added: ``defaults``')."""
    d = defaults or SchemeSettings()
    return SchemeSettings(mass_h=getattr(args, "mass_h", d.mass_h), mass_A=getattr(args, "mass_A", d.mass_A),
                          reaction=args.reaction, mobility=args.mobility, gauss_degree=args.gauss_degree)


class UsageError(InputError):
    """A bad command-line argument (exit 2)."""


class Progress(logging.Handler):
    """One status line on stderr for a run's ``step`` events: simulated time, dt, Newton and Krylov
    iterations, mass drift, nodes, and the wall time left at the rate of the last ``WINDOW`` seconds."""

    WINDOW = 300.0  # wall seconds over which the rate for the time left is measured

    def __init__(self, stream=None, interval: float | None = None):
        super().__init__()
        self.stream = stream or sys.stderr  # the one at the command's start (a test's capture too)
        self.tty = self.stream.isatty()
        self.interval = (0.2 if self.tty else 10.0) if interval is None else interval
        self.last = -math.inf
        # (wall seconds, t) of the rows seen, the oldest WINDOW or more ago
        self.samples: deque[tuple[float, float]] = deque()
        self.addFilter(lambda record: getattr(record, "event", None) == "step")

    def emit(self, record):
        self(record.data["row"], record.data["t_end"])

    def __call__(self, row: dict, t_end: float):
        wall, t = row["wall_seconds"], row["t"]
        self.samples.append((wall, t))
        while len(self.samples) > 2 and wall - self.samples[1][0] >= self.WINDOW:
            self.samples.popleft()
        now = time.perf_counter()
        if now - self.last < self.interval and t < t_end:
            return
        self.last = now
        frac = min(1.0, t / t_end)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        line = (f"[{bar}] t={t:.4g}/{t_end:g} dt={row['dt']:.2e} step={row['step']}"
                f" newton={row['newton_iterations']} krylov={row['krylov_iterations']}"
                f" mass_drift={row['mass_drift']:+.1e} nodes={row['nodes']}")
        wall0, t0 = self.samples[0]
        if t < t_end and t > t0 and wall > wall0:
            line += f" left={duration((t_end - t) * (wall - wall0) / (t - t0))}"
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self):
        if self.tty and self.samples:
            self.stream.write("\n")
        super().close()


class Messages(logging.Handler):
    """Every other progress event, one indented line on stderr, but a run's adaptations (hundreds
    in a run: adaptations.csv has them; the progress line shows the nodes). Warnings always."""

    QUIET = ("step", "adapt")

    def __init__(self, stream=None):
        super().__init__()
        self.stream = stream or sys.stderr
        self.addFilter(lambda r: r.levelno >= logging.WARNING or getattr(r, "event", None) not in self.QUIET)

    def emit(self, record):
        warning = "warning: " if record.levelno >= logging.WARNING else ""
        self.stream.write(f"  {warning}{record.getMessage()}\n")
        self.stream.flush()


class attached:
    """The command's progress handlers on the ``fem_avalanche`` logger, for one command."""

    def __enter__(self):
        self.level, self.handlers = LOGGER.level, [Progress(), Messages()]
        for h in self.handlers:
            LOGGER.addHandler(h)
        LOGGER.setLevel(logging.INFO)
        return self

    def __exit__(self, *exc):
        for h in self.handlers:
            LOGGER.removeHandler(h)
            h.close()
        LOGGER.setLevel(self.level)


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)
