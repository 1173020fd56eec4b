"""fem_avalanche: finite elements for the partial-fluidization model of granular avalanches.

One call per task, the same as the command of the same name (``fem-avalanche TASK``)::

    import fem_avalanche as fa
    fa.show_progress()                                   # progress messages on stderr
    s = fa.run("examples/quickstart.toml", "runs/demo", {"time.t_end": 20.0})   # -> RunSummary
    r = fa.load_run("runs/demo")                         # series, diagnostics, front as arrays
    sol = fa.soliton(h0=2.285)                           # -> SolitonReport (.soliton: Soliton)
    st = fa.stability(m=102.0, qs=[0.0, 0.03, 0.06])     # -> StabilityReport (.result: lambda(q))

and ``soliton_family``, ``stability_scan``, ``convergence``, ``mesh``, ``analyze``, ``render``,
``figure``, ``sweep``; their results; the config (``load_config``, ``Config`` and one dataclass per
section); ``Simulation`` (a run built from a config, to script); the line tools' lower routes
(``find_soliton``, ``reach``, ``both_members``, ``analyze_stability``); the errors.

The pieces, in the order data flows, are their subpackages' (each ``__init__`` lists its own):
``fem_avalanche.config`` -> ``.meshing`` (``rectangle``, ``load_mesh``, ``Adapter``) -> ``.solver``
(``P1System(domain, params, scheme)``, ``BDF2``) -> ``.onedim`` (the line problems) -> ``.runner``
(``TimeLoop`` with ``Observer`` records, ``Simulation``) -> ``.viz`` -> ``.study``.
"""
import os as _os

# numba colours its messages with colorama, whose exit handler writes ESC[0m to a terminal's
# stdout, and mpirun gives every rank a terminal: each MPI run ended with a stray "[0m". Set
# before anything imports numba (every module of the package imports this file first).
_os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")

from . import config, meshing, onedim, runner, solver, study, viz  # noqa: F401  (fa.meshing.rectangle, ...)
from .config import settings
from .config.loader import Config
from .config.loader import load as load_config
from .config.settings import *  # noqa: F403  (the section dataclasses: settings.__all__)
from .errors import ArgumentError, AvalancheError, ConfigError, InputError, SolveError
from .meshing.adapt import AdaptError
from .meshing.chutes import mesh
from .meshing.domain import MeshError
from .onedim.branches import Members, both_members
from .onedim.line_tools import (
    FamilyReport,
    SolitonReport,
    StabilityReport,
    soliton,
    soliton_family,
    stability,
    stability_scan,
)
from .onedim.soliton import Soliton, SolitonError, find_soliton, reach
from .onedim.stability import AlphaScan, StabilityResult
from .onedim.stability import analyze as analyze_stability
from .progress import show_progress
from .runner.execution import RunError, RunSummary
from .runner.runs import RunRecord, load_run, run
from .runner.simulation import Simulation
from .solver.timestep import TimeStepError
from .study.studies import SweepReport, convergence, sweep
from .study.verification import Study
from .viz.paper import Figure, figure
from .viz.render import FrontFrames, Rendering, analyze, render

__version__ = "0.1.0"

__all__ = [
    # one call per task (the commands)
    "run", "load_run", "soliton", "soliton_family", "stability", "stability_scan", "convergence", "mesh",
    "analyze", "render", "figure", "sweep", "show_progress",
    # their results
    "RunSummary", "RunRecord", "SolitonReport", "StabilityReport", "FamilyReport", "AlphaScan", "FrontFrames",
    "Rendering", "Figure", "SweepReport", "Study", "Members", "Soliton", "StabilityResult",
    # config
    "Config", "load_config", *settings.__all__,
    # a run to script, and the line tools' lower routes
    "Simulation", "find_soliton", "reach", "both_members", "analyze_stability",
    # errors
    "AvalancheError", "InputError", "ConfigError", "ArgumentError", "SolveError", "MeshError", "RunError",
    "TimeStepError", "SolitonError", "AdaptError",
]
