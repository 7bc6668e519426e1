"""The three objectives (docs/PROBLEM.md): one type instead of names compared as strings.

``Objective`` is a string enum (StrEnum), so ``Objective.TIME == "time"`` and it is written to JSON, CSV
and checkpoints as the plain name; ``Objective.of(name)`` checks a name.
"""

from __future__ import annotations

from enum import StrEnum


class Objective(StrEnum):
    DISTANCE = "distance"  # total transfer (idle) distance, m
    TIME = "time"  # makespan: the last vehicle's return, s
    FUEL = "fuel"  # total fuel, L

    @classmethod
    def of(cls, name: str | Objective) -> Objective:
        """The objective called ``name``; ValueError naming the choices otherwise."""
        try:
            return cls(name)
        except ValueError:
            raise ValueError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)}") from None

    @property
    def position(self) -> int:
        """Position in OBJECTIVES (the network's objective one-hot, the evaluators' columns)."""
        return OBJECTIVES.index(self.value)

    @property
    def unit(self) -> str:
        return _UNIT[self]

    @property
    def summary_key(self) -> str:
        """The figure's key in summary.json's ``totals`` (and Evaluation.totals())."""
        return _SUMMARY_KEY[self]

    @property
    def description(self) -> str:
        return _DESCRIPTION[self]


OBJECTIVES = tuple(o.value for o in Objective)
_UNIT = {Objective.DISTANCE: "m", Objective.TIME: "s", Objective.FUEL: "L"}
_SUMMARY_KEY = {Objective.DISTANCE: "transfer_distance_m", Objective.TIME: "makespan_s", Objective.FUEL: "fuel_l"}
_DESCRIPTION = {
    Objective.DISTANCE: "total transfer distance (m)",
    Objective.TIME: "makespan (s)",
    Objective.FUEL: "total fuel (L)",
}
