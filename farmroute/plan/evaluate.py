"""The one evaluator: transfer distance, work distance, time and fuel per vehicle and in total.

For vehicle k with route (i_1, e_1) … (i_n, e_n) (docs/PROBLEM.md, objectives):

- transfer ``s_k = O[k,i_1,e_1] + Σ D[i_j, i_{j+1}, 1-e_j, e_{j+1}] + E[k,i_n,1-e_n]``
- transfer time ``S_k``: the same sum over the travel-time tables of k's speed profile
  (``graph.travel``; each edge at its speed, docs/PROBLEM.md "Speeds")
- time ``t_k = S_k + Σ l_i / vw_k``
- fuel ``c_k = cf_k · S_k + cw_k · Σ l_i / vw_k`` (rate × time)

Totals: distance = Σ s_k, time = max t_k (makespan), fuel = Σ c_k. An unused vehicle costs
nothing. With the headland precedence (``headland: last | first``) a vehicle may have to wait
before a task; ``t_k`` then includes its waits (:mod:`farmroute.plan.precedence`), which cost no
distance and no fuel. The population evaluator (the solvers' inner loop) leaves waits out.
With tanks or shifts (``graph.resources``) a plan is driven with its service stops and day
breaks by :func:`farmroute.plan.stops.simulate`: transfer includes the trips to the service
points and home before a break, fuel the idling at a stop, and time is the end of the last day
on the working clock. The population evaluator leaves stops out (the solvers' inner loop).
Whole populations are evaluated at once (numpy, no Python loop over plans). The formula's pieces
(legs, time, fuel) are in :mod:`farmroute.plan.costs`, shared with the solvers' incremental
costs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from farmroute.plan.costs import between_legs, end_legs, timed_between_legs, vehicle_fuel_l, vehicle_time_s
from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import Deadlock, schedule
from farmroute.problem.task_graph import TaskGraph


@dataclass(frozen=True)
class PopulationEvaluation:
    transfer_m: np.ndarray  # (P, M)
    work_m: np.ndarray  # (P, M)
    time_s: np.ndarray  # (P, M)
    fuel_l: np.ndarray  # (P, M)
    transfer_s: np.ndarray | None = None  # (P, M): the transfer's seconds

    @property
    def distance(self) -> np.ndarray:
        return self.transfer_m.sum(axis=1)

    @property
    def makespan(self) -> np.ndarray:
        return self.time_s.max(axis=1)

    @property
    def fuel(self) -> np.ndarray:
        return self.fuel_l.sum(axis=1)

    def objective(self, name: str) -> np.ndarray:
        """Values of objective ``name`` (distance m, time s, fuel L), one per plan."""
        return _pick(name, self.distance, self.makespan, self.fuel)


def _pick(name: str, distance, makespan, fuel):
    return {Objective.DISTANCE: distance, Objective.TIME: makespan, Objective.FUEL: fuel}[Objective.of(name)]


def evaluate_population(
    graph: TaskGraph, order: np.ndarray, entrance: np.ndarray, vehicle: np.ndarray
) -> PopulationEvaluation:
    """Evaluate P plans given as arrays (P, N): line at each position, its entrance, its vehicle.

    A vehicle's route is its positions in increasing order (they need not be contiguous).
    """
    order = np.atleast_2d(np.asarray(order, dtype=np.int64))
    entrance = np.atleast_2d(np.asarray(entrance, dtype=np.int64))
    vehicle = np.atleast_2d(np.asarray(vehicle, dtype=np.int64))
    p, n = order.shape
    m = graph.n_vehicles
    srt = np.argsort(vehicle, axis=1, kind="stable")
    o = np.take_along_axis(order, srt, axis=1)
    e = np.take_along_axis(entrance, srt, axis=1)
    v = np.take_along_axis(vehicle, srt, axis=1)
    same = v[:, 1:] == v[:, :-1]
    legs = between_legs(graph.D, o, e) * same
    first = np.ones((p, n), dtype=bool)
    first[:, 1:] = ~same
    last = np.ones((p, n), dtype=bool)
    last[:, :-1] = ~same
    per_pos = graph.O[v, o, e] * first + end_legs(graph.E, v, o, e) * last
    per_pos[:, :-1] += legs
    idx = (np.arange(p)[:, None] * m + v).ravel()
    transfer = np.bincount(idx, weights=per_pos.ravel(), minlength=p * m).reshape(p, m)
    if graph.times is None:  # every leg at the transfer speed: no tables to gather
        transfer_s = transfer / graph.transfer_speed_mps
    else:
        tt = graph.times
        per_pos_s = tt.O_s[v, o, e] * first + end_legs(tt.E_s, v, o, e) * last
        per_pos_s[:, :-1] += timed_between_legs(tt.D_s, tt.profile[v[:, :-1]], o, e) * same
        transfer_s = np.bincount(idx, weights=per_pos_s.ravel(), minlength=p * m).reshape(p, m)
    work = np.bincount(idx, weights=graph.length_m[o].ravel(), minlength=p * m).reshape(p, m)
    vw = graph.work_speed_mps
    cf, cw = graph.transfer_fuel_lps, graph.work_fuel_lps
    return PopulationEvaluation(
        transfer_m=transfer,
        work_m=work,
        time_s=vehicle_time_s(transfer_s, work, vw),
        fuel_l=vehicle_fuel_l(transfer_s, work, vw, cf, cw),
        transfer_s=transfer_s,
    )


@dataclass(frozen=True)
class ResourceUse:
    """Per vehicle: service stops, days, material used or collected, time standing at service
    points; and what the drive found impossible (an empty tank, an overlong day)."""

    stops: np.ndarray  # (M,) int
    days: np.ndarray  # (M,) int
    material: np.ndarray  # (M,)
    service_s: np.ndarray  # (M,)
    violations: tuple[str, ...] = ()
    inner_stops: np.ndarray | None = None  # (M,) int: of ``stops``, inside tasks larger than the tank


@dataclass(frozen=True)
class Evaluation:
    """One plan's figures; per-vehicle arrays are indexed like the task graph's vehicles."""

    transfer_m: np.ndarray
    work_m: np.ndarray
    time_s: np.ndarray  # waits included
    fuel_l: np.ndarray
    wait_s: np.ndarray | None = None  # standing before a task that may not start yet (headland precedence)
    use: ResourceUse | None = None  # tanks and shifts
    transfer_s: np.ndarray | None = None  # driving between tasks (service trips included), seconds

    @property
    def distance_m(self) -> float:
        return float(self.transfer_m.sum())

    @property
    def work_distance_m(self) -> float:
        return float(self.work_m.sum())

    @property
    def makespan_s(self) -> float:
        return float(self.time_s.max())

    @property
    def total_fuel_l(self) -> float:
        return float(self.fuel_l.sum())

    def objective(self, name: str) -> float:
        return _pick(name, self.distance_m, self.makespan_s, self.total_fuel_l)

    def totals(self) -> dict:
        return {
            "transfer_distance_m": self.distance_m,
            "work_distance_m": self.work_distance_m,
            "makespan_s": self.makespan_s,
            "fuel_l": self.total_fuel_l,
        }


def evaluate(graph: TaskGraph, plan: Plan, objective: str | None = None) -> Evaluation:
    """The figures of one plan (the population evaluator on a population of one). With tanks or
    shifts the plan is driven with its stops; a plan without them has them placed for
    ``objective`` (which must then be given)."""
    if graph.has_resources:
        return _driven(graph, plan, objective)
    order, ent, veh = plan.to_arrays()
    if len(order) == 0:
        z = np.zeros(graph.n_vehicles)
        return Evaluation(z, z, z, z, transfer_s=z)
    pe = evaluate_population(graph, order[None], ent[None], veh[None])
    assert pe.transfer_s is not None
    if not graph.has_precedence:
        return Evaluation(pe.transfer_m[0], pe.work_m[0], pe.time_s[0], pe.fuel_l[0], transfer_s=pe.transfer_s[0])
    try:
        wait = schedule(graph, plan).total_wait_s
    except Deadlock:  # routes waiting on each other in a circle never finish
        wait = np.where([len(r) > 0 for r in plan.routes], np.inf, 0.0)
    return Evaluation(pe.transfer_m[0], pe.work_m[0], pe.time_s[0] + wait, pe.fuel_l[0], wait, None, pe.transfer_s[0])


def _driven(graph: TaskGraph, plan: Plan, objective: str | None) -> Evaluation:
    from farmroute.plan.plan import PlanError
    from farmroute.plan.stops import place_stops, simulate

    if plan.stops is None:
        if objective is None:
            raise PlanError(
                "with tanks or shifts a plan is evaluated with its stops: place them first or give the objective"
            )
        plan = place_stops(graph, plan, objective)
    drives = simulate(graph, plan)
    col = lambda a: np.array([getattr(d, a) for d in drives], dtype=float)  # noqa: E731
    use = ResourceUse(
        stops=col("stops").astype(int),
        days=col("days").astype(int),
        material=col("material"),
        service_s=col("service_s"),
        violations=tuple(v for d in drives for v in d.violations),
        inner_stops=col("inner_stops").astype(int),
    )
    return Evaluation(
        col("transfer_m"), col("work_m"), col("time_s"), col("fuel_l"), col("wait_s"), use, col("transfer_s")
    )
