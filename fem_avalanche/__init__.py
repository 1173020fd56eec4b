"""fem_avalanche: finite elements for the partial-fluidization model of granular avalanches.

The public API (everything in ``__all__``), in the order data flows::

    cfg = load_config("examples/quickstart.toml", {"time.t_end": 20.0})   # config
    sim = Simulation(cfg)                 # mesh -> model (P1System) -> stepper (BDF2)
    summary = sim.run("runs/demo")        # output: fields.pvd, diagnostics.csv, checkpoint.npz
    sim.h, sim.A                          # the final state on the dofs

or piece by piece: ``rectangle`` / ``load_mesh`` / ``chutes.build`` -> ``P1System(domain,
Parameters())`` -> ``BDF2(system, TimeOptions(), SolverOptions())`` -> ``advance``. Solitons:
``find_soliton``, ``soliton_with_mass``, ``reach``, both members on one deposit ``both_members``
(and ``branch_of``); their stability: ``analyze_stability``.
Adaptive meshes: ``Adapter(base, AdaptSettings(...)).adapted(domain, u)`` and ``Transfer(old, new)``.
"""
from .config import settings
from .config.loader import Config
from .config.loader import load as load_config
from .config.settings import *  # noqa: F403  (the section dataclasses: settings.__all__)
from .errors import AvalancheError, ConfigError, InputError, SolveError
from .meshing import chutes
from .meshing.adapt import Adapter, AdaptError
from .meshing.domain import Domain, MeshError, from_settings, rectangle, refined
from .meshing.domain import load as load_mesh
from .meshing.transfer import Transfer
from .onedim.branches import both_members, branch_of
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
from .onedim.stability import StabilityResult, TransverseStability, reduced_theory, scan_alpha
from .onedim.stability import analyze as analyze_stability
from .runner.analysis import FrontAnalysis, FrontTracker, fit_slope
from .runner.simulation import RunError, Simulation
from .solver.assembly import P1System
from .solver.timestep import BDF2, State, StepReport, TimeStepError
from .viz import plots

__version__ = "0.1.0"

__all__ = [
    # config
    "Config", "load_config", *settings.__all__,
    # meshes
    "Domain", "rectangle", "load_mesh", "refined", "from_settings", "chutes", "Adapter", "Transfer",
    # model, stepper, run
    "P1System", "BDF2", "State", "StepReport", "Simulation",
    # analysis and pictures
    "FrontAnalysis", "FrontTracker", "fit_slope", "plots",
    # solitons and their stability
    "Soliton", "find_soliton", "soliton_with_mass", "reach", "family", "continue_parameters", "velocity_slope",
    "both_members", "branch_of",
    "TransverseStability", "StabilityResult", "analyze_stability", "reduced_theory", "scan_alpha",
    # errors
    "AvalancheError", "InputError", "ConfigError", "SolveError", "MeshError", "RunError", "TimeStepError",
    "SolitonError", "AdaptError",
]
