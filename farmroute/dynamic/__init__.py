"""Dynamic replanning (docs/PROBLEM.md, "Dynamic replanning"): where each vehicle is at a moment T
(``states``), the second-phase problem and its task graph (``phase2``, ``graph``), and the
figures over both phases (``report``)."""

from farmroute.dynamic.phase2 import Phase1, Phase2, build_phase2, check_changes, solve_phase2
from farmroute.dynamic.report import DEFINITIONS, replan_report
from farmroute.dynamic.states import VehicleAtT

__all__ = [
    "DEFINITIONS",
    "Phase1",
    "Phase2",
    "VehicleAtT",
    "build_phase2",
    "check_changes",
    "replan_report",
    "solve_phase2",
]
