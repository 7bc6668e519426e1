"""``ortools``: the reference solver (optional extra ``farmroute[ortools]``).

Each (line, entrance) is an oriented node; the two nodes of a line form a mandatory disjunction
(exactly one is visited). One arc-cost evaluator per vehicle: an arc out of an oriented node
carries that line's work (entered at e, left at 1 − e) plus the transfer to the next node.
Makespan: a time dimension with per-vehicle transit times and a global span cost, warm-started
from the balanced greedy plan. Guided local search until the time limit.
"""

from __future__ import annotations

import time

import numpy as np

from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult, SolveStats
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import OptionalSolverMissing, fall_back, ordered, register
from farmroute.solvers.budgets import ORTOOLS_UNLIMITED_S
from farmroute.solvers.greedy import greedy_routes
from farmroute.solvers.stop import deadline_of

SCALE = {"distance": 10.0, "fuel": 1e5, "time": 10.0}  # decimetres, 10 µL, deciseconds


class OrToolsMissing(OptionalSolverMissing):
    pass


def _import():
    try:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2
    except ImportError:
        raise OrToolsMissing("the ortools solver needs OR-Tools: pip install 'farmroute[ortools]'") from None
    return pywrapcp, routing_enums_pb2


def arc_matrices(graph: TaskGraph):
    """Per vehicle, transfer metres T[k] and work metres W between all nodes.

    Nodes 0..2N-1 are (line i, entrance e) = 2i + e, then M start nodes, then M end nodes.
    """
    n, m = graph.n_lines, graph.n_vehicles
    size = 2 * n + 2 * m
    D, O, E = graph.D, graph.O, graph.E
    T = np.zeros((m, size, size))
    # line (i, e) -> line (j, f): leave i at 1 - e
    lines = D[:, :, ::-1, :].transpose(0, 2, 1, 3).reshape(2 * n, 2 * n)
    work = np.zeros((size, size))
    work[: 2 * n, :] = np.repeat(graph.length_m, 2)[:, None]
    for k in range(m):
        T[k, : 2 * n, : 2 * n] = lines
        T[k, 2 * n + k, : 2 * n] = O[k].reshape(-1)  # start -> (j, f)
        T[k, : 2 * n, 2 * n + m + k] = E[k][:, ::-1].reshape(-1)  # (i, e) -> end, leaving at 1 - e
    return T, work


def solve_ortools(
    graph: TaskGraph, objective: str, stop, seed: int, progress=None, fixed_first: dict | None = None, precedence=None
) -> Plan:
    pywrapcp, enums = _import()
    deadline = deadline_of(stop)  # the model building below counts against the time limit
    n, m = graph.n_lines, graph.n_vehicles
    T, work = arc_matrices(graph)
    # the same arcs in seconds, each vehicle on its speed profile's tables (graph.travel)
    by_profile: dict = {}  # one arc table per speed profile (vehicles with one profile share it)
    for p in graph.travel.profile:
        if int(p) not in by_profile:
            by_profile[int(p)] = arc_matrices(graph.timed(int(np.flatnonzero(graph.travel.profile == p)[0])))[0]
    Ts = [by_profile[int(p)][k] for k, p in enumerate(graph.travel.profile)]
    vw = graph.work_speed_mps
    cf, cw = graph.transfer_fuel_lps, graph.work_fuel_lps
    starts = [2 * n + k for k in range(m)]
    ends = [2 * n + m + k for k in range(m)]
    manager = pywrapcp.RoutingIndexManager(2 * n + 2 * m, m, starts, ends)
    routing = pywrapcp.RoutingModel(manager)

    def register_matrix(mat):
        rows = np.rint(mat).astype(np.int64).tolist()
        return routing.RegisterTransitCallback(lambda a, b: rows[manager.IndexToNode(a)][manager.IndexToNode(b)])

    times = [(Ts[k] + work / vw[k]) * SCALE["time"] for k in range(m)]
    obj = Objective.of(objective)
    if obj is Objective.DISTANCE:
        costs = [T[k] * SCALE["distance"] for k in range(m)]
    elif obj is Objective.FUEL:
        costs = [(cf[k] * Ts[k] + cw[k] * work / vw[k]) * SCALE["fuel"] for k in range(m)]
    else:  # makespan through the span cost; transfer distance breaks ties
        costs = [T[k] * SCALE["distance"] * 0.01 for k in range(m)]
    for k in range(m):
        routing.SetArcCostEvaluatorOfVehicle(register_matrix(costs[k]), k)
    if obj is Objective.TIME:
        cbs = [register_matrix(times[k]) for k in range(m)]
        horizon = int(sum(t.max() for t in times) * (n + 2)) + 1
        routing.AddDimensionWithVehicleTransits(cbs, 0, min(horizon, 2**62), True, "time")
        routing.GetDimensionOrDie("time").SetGlobalSpanCostCoefficient(1000)
    for i in range(n):
        routing.AddDisjunction([manager.NodeToIndex(2 * i), manager.NodeToIndex(2 * i + 1)])
    for k, (i, e) in (fixed_first or {}).items():  # a forced first task: the arc out of k's start
        routing.solver().Add(routing.NextVar(routing.Start(int(k))) == manager.NodeToIndex(2 * int(i) + int(e)))

    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = enums.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = enums.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    warm = greedy_routes(graph, objective, fixed_first)
    seconds = ORTOOLS_UNLIMITED_S if deadline is None else max(deadline - time.perf_counter(), 0.1)
    params.time_limit.FromMilliseconds(int(seconds * 1000))
    solution = _search(routing, [[2 * i + e for i, e in r] for r in warm], params)
    if solution is None:
        record = fall_back(
            "ortools", "greedy", f"OR-Tools found no solution in {seconds:.1f} s (status {routing.status()})"
        )
        return ordered(SolveResult(Plan.from_lists(warm), fallback=record), precedence, objective, fixed_first)
    routes = []
    for k in range(m):
        idx, route = routing.Start(k), []
        idx = solution.Value(routing.NextVar(idx))
        while not routing.IsEnd(idx):
            node = manager.IndexToNode(idx)
            route.append(divmod(node, 2))
            idx = solution.Value(routing.NextVar(idx))
        routes.append(route)
    details = {"ortools_objective": solution.ObjectiveValue(), "time_limit_s": seconds}
    return ordered(
        SolveResult(Plan.from_lists(routes), stats=SolveStats(details=details)), precedence, objective, fixed_first
    )


def _search(routing, warm_routes, params):
    """Guided local search from the warm start (or from OR-Tools' own first solution when the
    warm start does not fit the model); None when OR-Tools finds no solution."""
    initial = routing.ReadAssignmentFromRoutes(warm_routes, True)
    return (
        routing.SolveFromAssignmentWithParameters(initial, params)
        if initial is not None
        else routing.SolveWithParameters(params)
    )


register(
    "ortools",
    "OR-Tools routing with guided local search (reference; extra farmroute[ortools])",
    capabilities=("fixed_first", "progress", "precedence", "speeds"),
)(solve_ortools)
