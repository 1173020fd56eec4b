"""Line problems: the steady travelling soliton (``steady``, ``banded``, ``relaxation``), its
continuation and routes (``arclength``, ``soliton``), the automatic resolution (``resolution``),
the two members on one deposit (``branches``), its transverse stability (``stability``), and the
line tools in one call each (``line_tools``; ``fem_avalanche.soliton`` and ``.stability`` are its
``soliton`` and ``stability``, left out here so as not to hide the modules of those names)."""
from .branches import Members, both_members, branch_of
from .line_tools import FamilyReport, SolitonReport, StabilityReport, soliton_family, stability_scan
from .soliton import (
           Soliton,
           SolitonError,
           continue_parameters,
           family,
           find_soliton,
           reach,
           soliton_with_mass,
           velocity_slope,
)
from .stability import AlphaScan, StabilityResult, TransverseStability, reduced_theory, scan_alpha
from .stability import analyze as analyze_stability

__all__ = ["Soliton", "SolitonError", "find_soliton", "reach", "soliton_with_mass", "family", "continue_parameters",
           "velocity_slope", "Members", "both_members", "branch_of", "TransverseStability", "StabilityResult",
           "AlphaScan", "analyze_stability", "reduced_theory", "scan_alpha", "SolitonReport", "StabilityReport",
           "FamilyReport", "soliton_family", "stability_scan"]
