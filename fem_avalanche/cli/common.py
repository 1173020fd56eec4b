"""What the commands share: the output-directory rule, progress lines, argument parsing helpers."""
from __future__ import annotations

import math
import os
import re
import sys
import time
from collections import deque

from ..errors import InputError
from ..runner.output import LOCK


class UsageError(InputError):
    """A bad command-line argument (exit 2)."""


class Progress:
    """One status line on stderr: simulated time, dt, Newton and Krylov iterations, mass drift,
    nodes, and the wall time left at the rate of the last ``WINDOW`` seconds."""

    WINDOW = 300.0  # wall seconds over which the rate for the time left is measured

    def __init__(self, stream=sys.stderr, interval: float | None = None):
        self.stream, self.tty = stream, stream.isatty()
        self.interval = (0.2 if self.tty else 10.0) if interval is None else interval
        self.last = -math.inf
        self.samples = deque()  # (wall seconds, t) of the rows seen, the oldest WINDOW or more ago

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
        if self.tty:
            self.stream.write("\n")


def duration(seconds: float) -> str:
    """45s, 12m05s, 3h07m."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def prepare_out(out: str, restart: bool, force: bool, names, series: bool = False) -> None:
    """Refuse a non-empty ``out`` unless ``force`` (then remove only ``names`` and, for a run's
    ``series``, the frames its fields.pvd lists and the pictures render made of them) or
    ``restart`` (then it must hold a checkpoint). Call it only once the new input is checked."""
    if not out:
        raise UsageError("--out must name a directory")
    if restart:
        if not os.path.exists(os.path.join(out, "checkpoint.npz")):
            raise UsageError(f"--restart: no checkpoint.npz in {out}")
        return
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out {out} exists and is not a directory")
    present = [n for n in os.listdir(out) if n != LOCK] if os.path.isdir(out) else []
    if not present:
        return
    if not force:
        hint = " or --restart to continue the run" if series else ""
        raise UsageError(f"output directory {out} is not empty; use --force to replace its results{hint}")
    remove = set(names)
    if series:
        remove |= set(_listed_frames(out)) | {n for n in present if re.fullmatch(r"h_t[-+.0-9e]+\.png", n)}
    for name in present:  # only what the command wrote; anything else stays
        if name in remove:
            os.unlink(os.path.join(out, name))


def _listed_frames(out: str) -> list[str]:
    """The VTU files an existing fields.pvd lists (none if it is missing or unreadable)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(os.path.join(out, "fields.pvd")).getroot()
    except (OSError, ET.ParseError):
        return []
    return [os.path.basename(d.get("file", "")) for d in root.iter("DataSet") if d.get("file")]


def parse_range(text: str, flag: str):
    """``a:b:n`` -> (a, b, n), finite with a < b and n >= 2."""
    try:
        a, b, n = text.split(":")
        a, b, n = float(a), float(b), int(n)
    except ValueError:
        raise UsageError(f"{flag}: a range must be a:b:n (e.g. 2.1:2.4:7), got {text!r}") from None
    if n < 2 or not a < b or not (math.isfinite(a) and math.isfinite(b)):
        raise UsageError(f"{flag}: a range a:b:n needs finite a < b and n >= 2, got {text!r}")
    return a, b, n


def parse_levels(text: str, kind, largest: int):
    try:
        vals = [kind(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"--levels must be comma-separated {kind.__name__}s, got {text!r}") from None
    if len(vals) < 2 or any(v <= 0 for v in vals) or any(b <= a for a, b in zip(vals, vals[1:])):
        raise UsageError(f"--levels needs at least two increasing positive values, got {text!r}")
    if vals[-1] > largest:
        raise UsageError(f"--levels: {vals[-1]} is too large for this study; at most {largest}")
    return vals
