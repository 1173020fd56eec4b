"""A 2D run in one call, and a run directory read back.

* ``run(config, out_dir, overrides=None, restart=False, overwrite=False)``: the run a config
  describes (``Simulation``), with the command line's rules for the directory.
* ``load_run(run_dir)``: what a run wrote, as arrays: the series' frames, the diagnostics columns,
  the front x0(y, t), the adaptations, and its config.
"""
from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..arguments import checked
from ..config import loader as config_mod
from ..config.loader import Config
from ..errors import InputError
from ..files import ADAPTATIONS, CONFIG, DIAGNOSTICS, FRONT, PVD
from .observers import summary_numbers
from .output import load_front, read_diagnostics, read_series
from .simulation import RunSummary, Simulation


@checked
def run(config: Config | str, out_dir: str, overrides: dict | list | None = None, restart: bool = False,
        overwrite: bool = False) -> RunSummary:
    """Run the simulation ``config`` describes into ``out_dir``.

    Parameters
    ----------
    config : a ``Config``, or the path of a TOML file.
    out_dir : the run directory: new or empty, unless ``restart`` or ``overwrite``.
    overrides : ``{"section.key": value}`` (or ``["section.key=value", ...]``) applied to a TOML file.
    restart : continue the run in out_dir from its checkpoint (the config may change only what a
        restart allows: ``Config.restart_differences``).
    overwrite : replace a run's results in out_dir (only the files a run writes are removed).

    Returns
    -------
    RunSummary
    """
    if isinstance(config, str):
        config = config_mod.load(config, overrides or {})
    elif overrides:
        raise InputError("overrides apply to a config file; change a Config with dataclasses.replace")
    return Simulation(config).run(out_dir, restart=restart, overwrite=overwrite)


@dataclass
class RunRecord:
    """A run directory's results. ``diagnostics``: column -> array, a row per accepted step;
    ``frames``: (t, path) of the VTU series; ``front``: t, y, x0 (x0[k, j]: the leading edge on line
    y_j at t_k), or None; ``adaptations``: column -> array (empty on a fixed mesh).

    Attributes
    ----------
    run_dir : str
        The run directory.
    config : Config
        Its config.toml.
    frames : list of (float, str)
        (t, path) of each VTU frame that fields.pvd lists.
    diagnostics : dict of str to ndarray
        diagnostics.csv: a column per name, a row per accepted step.
    front : dict or None
        front.npz: ``t`` (nt,), ``y`` (lines,), ``x0`` (nt, lines); None if the run wrote none.
    adaptations : dict of str to ndarray
        adaptations.csv's columns (empty on a fixed mesh).
    """
    run_dir: str
    config: Config
    frames: list[tuple[float, str]]
    diagnostics: dict[str, np.ndarray]
    front: dict | None
    adaptations: dict[str, np.ndarray] = field(default_factory=dict)

    def summary(self) -> RunSummary:
        """The summary of the run as far as it went (from its last diagnostics row)."""
        d = self.diagnostics
        if not len(d["t"]):
            raise InputError(f"{os.path.join(self.run_dir, DIAGNOSTICS)}: no steps yet")
        last = {k: v[-1] for k, v in d.items()}
        extra: dict[str, Any] = {}
        if self.config.adapt.enabled:
            errors = self.adaptations.get("transfer_error", np.zeros(0))
            extra = dict(adaptations=len(errors), transfer_error_max=float(errors.max(initial=0.0)))
        return RunSummary(t=float(last["t"]), steps=int(last["step"]), rejected=int(d["rejected"].sum()),
                          mass_drift=float(last["mass_drift"]), h_min=float(last["h_min"]),
                          h_max=float(last["h_max"]), A_max=float(last["A_max"]),
                          mesh=f"{int(last['nodes'])} nodes", out_dir=self.run_dir, **summary_numbers(d), **extra)


@checked
def load_run(run_dir: str) -> RunRecord:
    """Read a run directory (finished, stopped or running).

    Parameters
    ----------
    run_dir : a directory a run wrote (config.toml, diagnostics.csv, fields.pvd).

    Returns
    -------
    RunRecord : its config, frames, diagnostics and front as arrays; ``summary()``.
    """
    if not os.path.isdir(run_dir):
        raise InputError(f"no run directory {run_dir}")
    for name in (CONFIG, DIAGNOSTICS, PVD):
        if not os.path.isfile(os.path.join(run_dir, name)):
            raise InputError(f"no {name} in {run_dir}: not a run directory")
    cfg = config_mod.load(os.path.join(run_dir, CONFIG))
    front = load_front(run_dir) if os.path.exists(os.path.join(run_dir, FRONT)) else None
    adaptations = {}
    path = os.path.join(run_dir, ADAPTATIONS)
    if os.path.exists(path):
        with open(path) as f:
            rows = list(csv.DictReader(f))
        adaptations = {k: np.array([float(r[k]) for r in rows]) for k in (rows[0] if rows else [])}
    return RunRecord(run_dir, cfg, read_series(run_dir), read_diagnostics(os.path.join(run_dir, DIAGNOSTICS)),
                     front, adaptations)
