"""fem_avalanche: finite elements for the partial-fluidization model of granular avalanches.

One call per task, the same as the command of the same name (``fem-avalanche TASK``)::

    import fem_avalanche as fa
    fa.show_progress()                                   # progress messages on stderr
    s = fa.run("examples/quickstart.toml", "runs/demo", {"time.t_end": 20.0})   # -> RunSummary
    r = fa.load_run("runs/demo")                         # series, diagnostics, front as arrays
    sol = fa.soliton(h0=2.285)                           # -> SolitonReport (.soliton: Soliton)
    st = fa.stability(m=102.0, qs=[0.0, 0.03, 0.06])     # -> StabilityReport (.result: lambda(q))

and ``soliton_family``, ``stability_scan``, ``convergence``, ``mesh``, ``analyze``, ``render``, ``figure``,
``sweep``. Piece by piece, in the order data flows: ``load_config`` -> ``rectangle`` /
``load_mesh`` / ``chutes.build`` -> ``P1System(domain, Parameters())`` -> ``BDF2(system,
TimeOptions(), SolverOptions())`` -> ``TimeLoop`` with observers; or ``Simulation(cfg).run(out)``.
Lower-level line tools: ``find_soliton`` (one Newton solve on one line), ``reach``,
``both_members``, ``analyze_stability``. Adaptive meshes: ``Adapter``, ``Transfer``, ``AdaptiveMesh``.
"""
from .config import settings
from .config.loader import Config
from .config.loader import load as load_config
from .config.settings import *  # noqa: F403  (the section dataclasses: settings.__all__)
from .errors import ArgumentError, AvalancheError, ConfigError, InputError, SolveError
from .meshing import chutes
from .meshing.adapt import Adapter, AdaptError
from .meshing.chutes import mesh
from .meshing.domain import Domain, MeshError, from_settings, rectangle, refined
from .meshing.domain import load as load_mesh
from .meshing.transfer import Transfer
from .onedim.branches import Members, both_members, branch_of
from .onedim.soliton import (
    Soliton,
    SolitonError,
    continue_parameters,
    family,
    find_soliton,
    reach,
    soliton_with_mass,
    velocity_slope,
)
from .onedim.stability import AlphaScan, StabilityResult, TransverseStability, reduced_theory, scan_alpha
from .onedim.stability import analyze as analyze_stability
from .onedim.tasks import (
    FamilyReport,
    SolitonReport,
    StabilityReport,
    soliton,
    soliton_family,
    stability,
    stability_scan,
)
from .progress import show_progress
from .runner.adaptive import AdaptiveMesh, Discretization
from .runner.analysis import FrontAnalysis, FrontTracker, fit_slope
from .runner.loop import Observer, TimeLoop
from .runner.simulation import RunError, RunSummary, Simulation
from .runner.tasks import RunRecord, load_run, run
from .solver.assembly import P1System
from .solver.timestep import BDF2, State, StepReport, TimeStepError
from .study.tasks import SweepReport, convergence, sweep
from .viz import plots
from .viz.figures import Figure, figure
from .viz.render import FrontFrames, Rendering, analyze, render

__version__ = "0.1.0"

__all__ = [
    # one call per task (the commands)
    "run", "load_run", "soliton", "soliton_family", "stability", "stability_scan", "convergence", "mesh",
    "analyze", "render", "figure", "sweep", "show_progress",
    # their results
    "RunSummary", "RunRecord", "SolitonReport", "StabilityReport", "FamilyReport", "AlphaScan", "FrontFrames",
    "Rendering", "Figure", "SweepReport", "Members",
    # config
    "Config", "load_config", *settings.__all__,
    # meshes
    "Domain", "rectangle", "load_mesh", "refined", "from_settings", "chutes", "Adapter", "Transfer",
    # model, stepper, run loop
    "P1System", "BDF2", "State", "StepReport", "Discretization", "AdaptiveMesh", "TimeLoop", "Observer",
    "Simulation",
    # analysis and pictures
    "FrontAnalysis", "FrontTracker", "fit_slope", "plots",
    # line tools: solitons and their stability
    "Soliton", "find_soliton", "soliton_with_mass", "reach", "family", "continue_parameters", "velocity_slope",
    "both_members", "branch_of",
    "TransverseStability", "StabilityResult", "analyze_stability", "reduced_theory", "scan_alpha",
    # errors
    "AvalancheError", "InputError", "ConfigError", "ArgumentError", "SolveError", "MeshError", "RunError",
    "TimeStepError", "SolitonError", "AdaptError",
]
