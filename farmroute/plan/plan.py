"""A plan: per vehicle an ordered list of (line, entrance) pairs, by index into the task graph."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from farmroute.plan.objective import OBJECTIVES, Objective  # noqa: F401 - the names, re-exported
from farmroute.problem.task_graph import TaskGraph


class PlanError(ValueError):
    """A plan that does not fit its task graph (a line missing or twice, a bad entrance, …)."""


STOP_KINDS = ("service", "break", "service_break", "break_service")


class Stop(NamedTuple):
    """What a vehicle does in the gap ``before`` position ``before`` of its route (0: leaving its
    start, ``len(route)``: going to its end): ``service`` drives to service point ``point``,
    refills or unloads and drives on; ``break`` ends the day at the end point and starts the next
    at the start point; ``service_break`` serves on the way home, ``break_service`` on the way out
    the next morning (``point`` -1 for a plain break)."""

    before: int
    kind: str
    point: int = -1


@dataclass(frozen=True)
class Plan:
    """``routes[k]`` is vehicle k's route: a tuple of (line index, entrance 0/1) in working order;
    with tanks or shifts, ``stops[k]`` its service stops and day breaks (None: not placed yet,
    :func:`farmroute.plan.stops.place_stops`).

    Only the routes: who planned them and how is the run's record (farmroute.plan.result)."""

    routes: tuple[tuple[tuple[int, int], ...], ...]
    stops: tuple[tuple[Stop, ...], ...] | None = None

    @classmethod
    def from_lists(cls, routes) -> Plan:
        return cls(tuple(tuple((int(i), int(e)) for i, e in r) for r in routes))

    def with_stops(self, stops) -> Plan:
        return replace(self, stops=tuple(tuple(Stop(int(b), str(k), int(p)) for b, k, p in s) for s in stops))

    def without_stops(self) -> Plan:
        return replace(self, stops=None)

    @classmethod
    def from_arrays(cls, order: np.ndarray, entrance: np.ndarray, vehicle: np.ndarray, n_vehicles: int) -> Plan:
        """From the population layout (one row): positions in order, each with its vehicle."""
        routes: list[list[tuple[int, int]]] = [[] for _ in range(n_vehicles)]
        for i, e, k in zip(order.tolist(), entrance.tolist(), vehicle.tolist()):
            routes[k].append((i, e))
        return cls.from_lists(routes)

    def to_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(order, entrance, vehicle) with each vehicle's route as one contiguous block."""
        order, ent, veh = [], [], []
        for k, r in enumerate(self.routes):
            for i, e in r:
                order.append(i)
                ent.append(e)
                veh.append(k)
        return np.array(order, dtype=np.int64), np.array(ent, dtype=np.int64), np.array(veh, dtype=np.int64)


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
