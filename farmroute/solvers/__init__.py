"""Solvers: ``solve(graph, objective, stop, seed) -> Plan``, looked up by name in a registry."""

from farmroute.solvers.base import SOLVERS, UnknownSolver, available, solve

__all__ = ["SOLVERS", "UnknownSolver", "available", "solve"]
