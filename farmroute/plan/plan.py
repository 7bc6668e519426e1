"""A plan: per vehicle an ordered list of (line, entrance) pairs, by index into the task graph."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from farmroute.problem.task_graph import TaskGraph

OBJECTIVES = ("distance", "time", "fuel")


class PlanError(ValueError):
    """A plan that does not fit its task graph (a line missing or twice, a bad entrance, …)."""


@dataclass(frozen=True)
class Plan:
    """``routes[k]`` is vehicle k's route: a tuple of (line index, entrance 0/1) in working order."""

    routes: tuple[tuple[tuple[int, int], ...], ...]
    solver: str = ""
    objective: str = ""
    seed: int | None = None
    runtime_s: float = 0.0
    # set when the solver asked for could not plan and another one did:
    # {"from": asked, "to": the solver that planned, "reason": why} (farmroute.solvers.fall_back)
    fallback: dict | None = None
    stats: dict = field(default_factory=dict, compare=False)

    @property
    def label(self) -> str:
        """The solver for a title: the one that planned, and the one asked for if it fell back."""
        return solver_label(self.solver, self.planned_by)

    @property
    def planned_by(self) -> str:
        """The solver that made the plan: the fallback's, if the one asked for handed over."""
        fb = self.fallback
        after = self.solver[self.solver.index("+") :] if "+" in self.solver else ""  # e.g. "+ls" (--polish)
        if isinstance(fb, dict) and fb.get("to"):
            return str(fb["to"]) + after
        if isinstance(fb, str) and fb:  # plan folders written before the record had fields
            return fb.split(" ", 1)[0] + after
        return self.solver

    @classmethod
    def from_lists(cls, routes, **meta) -> Plan:
        return cls(tuple(tuple((int(i), int(e)) for i, e in r) for r in routes), **meta)

    @classmethod
    def from_arrays(cls, order: np.ndarray, entrance: np.ndarray, vehicle: np.ndarray, n_vehicles: int, **meta) -> Plan:
        """From the population layout (one row): positions in order, each with its vehicle."""
        routes: list[list[tuple[int, int]]] = [[] for _ in range(n_vehicles)]
        for i, e, k in zip(order.tolist(), entrance.tolist(), vehicle.tolist()):
            routes[k].append((i, e))
        return cls.from_lists(routes, **meta)

    def to_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(order, entrance, vehicle) with each vehicle's route as one contiguous block."""
        order, ent, veh = [], [], []
        for k, r in enumerate(self.routes):
            for i, e in r:
                order.append(i)
                ent.append(e)
                veh.append(k)
        return np.array(order, dtype=np.int64), np.array(ent, dtype=np.int64), np.array(veh, dtype=np.int64)

    def with_meta(self, **meta) -> Plan:
        from dataclasses import replace

        return replace(self, **meta)


def solver_label(solver: str, planned_by: str) -> str:
    """``planned_by``, saying which solver was asked for when they differ (a fallback)."""
    return solver if planned_by == solver else f"{planned_by} (fallback from {solver})"


def validate(graph: TaskGraph, plan: Plan) -> None:
    """Every line exactly once, entrances 0/1, one route per vehicle of the graph."""
    if len(plan.routes) != graph.n_vehicles:
        raise PlanError(f"plan has {len(plan.routes)} routes for {graph.n_vehicles} vehicles")
    seen = np.zeros(graph.n_lines, dtype=np.int64)
    for k, route in enumerate(plan.routes):
        for i, e in route:
            if not 0 <= i < graph.n_lines:
                raise PlanError(f"vehicle {graph.vehicles[k].name}: line index {i} does not exist")
            if e not in (0, 1):
                raise PlanError(
                    f"vehicle {graph.vehicles[k].name}: entrance {e} of line {graph.line_ids[i]} is not 0 or 1"
                )
            seen[i] += 1
    if (seen != 1).any():
        missing = [graph.line_ids[i] for i in np.flatnonzero(seen == 0)]
        twice = [graph.line_ids[i] for i in np.flatnonzero(seen > 1)]
        parts = []
        if missing:
            parts.append(f"{len(missing)} line(s) never worked (e.g. {', '.join(missing[:3])})")
        if twice:
            parts.append(f"{len(twice)} line(s) worked more than once (e.g. {', '.join(twice[:3])})")
        raise PlanError("; ".join(parts))
