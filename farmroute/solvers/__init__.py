"""Solvers: ``solve(graph, objective, stop, seed, params=None) -> SolveResult``, looked up by name in a registry."""

from farmroute.solvers.base import (
    SOLVERS,
    FallbackRefused,
    UnknownSolver,
    UnsupportedSolver,
    available,
    fall_back,
    solve,
    supports_fixed_first,
)

__all__ = [
    "SOLVERS",
    "FallbackRefused",
    "UnknownSolver",
    "UnsupportedSolver",
    "available",
    "fall_back",
    "solve",
    "supports_fixed_first",
]
