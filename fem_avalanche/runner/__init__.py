"""A 2D run: ``Simulation`` builds it from a config (``simulation``), ``execution`` carries it out
in its directory, ``TimeLoop`` steps it with its ``Observer`` records (``loop``, ``observers``) on
a fixed or adaptive mesh (``adaptive``), ``checkpoint`` owns the checkpoint format, ``output``
the other files, ``analysis`` the front, ``sampling`` the fields along its lines; ``runs`` holds
``run`` and ``load_run``, and ``checkup`` says what a run directory holds."""
from .adaptive import AdaptiveMesh, Discretization
from .analysis import FrontAnalysis, FrontTracker, fit_slope
from .checkup import check_run
from .execution import RunError, RunSummary
from .loop import Observer, TimeLoop
from .runs import RunRecord, load_run, run
from .simulation import Simulation

__all__ = ["Simulation", "run", "load_run", "RunSummary", "RunRecord", "RunError", "TimeLoop", "Observer",
           "Discretization", "AdaptiveMesh", "FrontAnalysis", "FrontTracker", "fit_slope", "check_run"]
