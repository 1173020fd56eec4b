"""Studies made of many computations: growth rates from 2D runs (``growth``), convergence studies
(``verification``; of any run config: ``refinement``), sweeps, their members' launches and their
Dask ensembles (``sweep``, ``launch``, ``ensemble``), and ``convergence`` and ``sweep`` in one
call each (``studies``; ``fem_avalanche.sweep`` is its ``sweep``, left out here so as not to
hide the module)."""
from .growth import GrowthMeasurement, measure, measure_adaptive
from .studies import SweepReport, convergence
from .verification import Study

__all__ = ["convergence", "Study", "SweepReport", "measure", "measure_adaptive", "GrowthMeasurement"]
