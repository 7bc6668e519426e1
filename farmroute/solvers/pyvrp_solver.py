"""``pyvrp``: PyVRP's hybrid genetic search as an independent reference (extra ``farmroute[pyvrp]``).

Each (task, entrance) is a client; a task's two clients form a required, mutually exclusive
client group (exactly one is visited). Every vehicle is its own vehicle type with its own
routing profile (its speeds and fuel rates): leaving a client carries that task's work (entered
at ``e``, left at ``1 - e``) plus the transfer to the next location. Tanks: each client delivers
(``apply``) or picks up (``collect``) its task's demand, the vehicle's capacity bounds a trip and
the service points are reload depots (``reload_depots``, any number of reloads) whose service
duration is the stop's. Shifts: a vehicle type has ``shift_duration`` = the shift and as many
vehicles as days may be needed; its routes are its days, concatenated (in PyVRP's order) into
the vehicle's task sequence. Start and end points are depots of their own.

The objective: distance — the transfer metres; fuel — each vehicle's litres (transfer and
work); time — PyVRP has no makespan objective, so it minimises the total duration of all
routes (the sum of the vehicles' driving and working times; a reload's service time counts
in the shift, not in the cost) and the makespan is left to the stops placed afterwards. Each
extra route (day) of a vehicle leaves its start full, where farmroute carries the tank over
the night: the stops farmroute places decide. The plan returned is the task sequences: farmroute places its own
stops and day breaks on them (farmroute.plan.stops, optimal for the sequence, so never worse
than PyVRP's own reloads under the same model). A task larger than the smallest tank is given
to PyVRP as that tank's load: the stops inside it (farmroute.plan.stops.inner_stops) are placed
by farmroute. Integer data: decimetres, millilitres × 10,
deciseconds, demand in 1/100 of the unit (capacities rounded down, demands up).
"""

from __future__ import annotations

import math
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

SCALE = {"distance": 10.0, "fuel": 1e4, "time": 10.0, "demand": 100.0}
BIG = 2**40  # a forbidden arc (PyVRP's missing value is 2**44)


class PyvrpMissing(OptionalSolverMissing):
    pass


def _import():
    try:
        import pyvrp
        import pyvrp.stop
    except ImportError:
        raise PyvrpMissing("the pyvrp solver needs PyVRP: pip install 'farmroute[pyvrp]'") from None
    return pyvrp


def _days_needed(graph: TaskGraph, k: int) -> int:
    """Routes (days) vehicle ``k`` may use: enough for the whole farm on that vehicle alone."""
    r = graph.resources
    if r is None or not math.isfinite(r.shift_s[k]):
        return 1
    work = graph.length_m.sum() / graph.work_speed_mps[k]
    tt = graph.travel
    far = tt.O_s[k].max() + tt.E_s[k].max()
    return int(min(graph.n_lines, math.ceil(work / max(r.shift_s[k] - far, 1.0)) + 1))


def _matrices(graph: TaskGraph, objective: str):
    """Locations: M start depots, M end depots, P service depots, then 2N clients (2i + e).
    Per vehicle the integer cost ("distance") and duration matrices."""
    n, m = graph.n_lines, graph.n_vehicles
    r = graph.resources
    p = 0 if r is None or not r.has_tanks else r.n_points
    size = 2 * m + p + 2 * n
    c0 = 2 * m + p
    vw = graph.work_speed_mps
    cf, cw = graph.transfer_fuel_lps, graph.work_fuel_lps
    obj = Objective.of(objective)
    costs, durations = [], []
    work = np.repeat(graph.length_m, 2)
    for k in range(m):
        T = _arcs(graph, k, p, size, c0)  # metres
        Ts = _arcs(graph.timed(k), k, p, size, c0)  # seconds on the vehicle's speed profile
        W = np.zeros(size)
        W[c0:] = work
        dur = Ts + W[:, None] / vw[k]
        if obj is Objective.DISTANCE:
            cost = T * SCALE["distance"]
        elif obj is Objective.FUEL:
            cost = (cf[k] * Ts + cw[k] * W[:, None] / vw[k]) * SCALE["fuel"]
        else:
            cost = dur * SCALE["time"]
        np.fill_diagonal(cost, 0.0)
        np.fill_diagonal(dur, 0.0)
        costs.append(np.where(np.isfinite(cost), np.rint(cost), BIG).astype(np.int64))
        durations.append(np.where(np.isfinite(dur), np.rint(dur * SCALE["time"]), BIG).astype(np.int64))
    return costs, durations, c0, p


def _arcs(g: TaskGraph, k: int, p: int, size: int, c0: int) -> np.ndarray:
    """Vehicle ``k``'s arc matrix (size × size) from ``g``'s tables (metres, or seconds on a
    timed graph): its start and end, the service depots, the clients 2i + e."""
    n, m = g.n_lines, g.n_vehicles
    r = g.resources
    T = np.full((size, size), np.inf)
    T[c0:, c0:] = g.D[:, :, ::-1, :].transpose(0, 2, 1, 3).reshape(2 * n, 2 * n)  # (i,e) -> (j,f)
    T[k, c0:] = g.O[k].reshape(-1)
    T[c0:, m + k] = g.E[k][:, ::-1].reshape(-1)
    if p and r is not None:
        T[c0:, 2 * m : c0] = r.to_point_m[:, ::-1, :].reshape(2 * n, p)  # leaving (i, e) at 1 - e
        T[2 * m : c0, c0:] = r.from_point_m.reshape(p, 2 * n)
        T[k, 2 * m : c0] = r.start_to_point_m[k]
        T[2 * m : c0, m + k] = r.point_to_end_m[k]
        T[2 * m : c0, 2 * m : c0] = np.inf  # no drive from one service point straight to another
    T[k, m + k] = 0.0  # an unused vehicle (or day)
    np.fill_diagonal(T, 0.0)
    return T


def _data(pyvrp, graph: TaskGraph, objective: str):
    n, m = graph.n_lines, graph.n_vehicles
    r = graph.resources
    costs, durations, c0, p = _matrices(graph, objective)
    locations = [pyvrp.Location(0.0, 0.0) for _ in range(c0 + 2 * n)]
    service = 0 if r is None else int(round(r.service_s * SCALE["time"]))
    depots = [pyvrp.Depot(q) for q in range(2 * m)] + [
        pyvrp.Depot(q, service_duration=service) for q in range(2 * m, c0)
    ]
    tanks = r is not None and r.has_tanks
    clients = []
    smallest = float(np.min(r.capacity)) if tanks else 0.0
    for i in range(n):
        # a task larger than a tank loads as the smallest tank: the stops inside it are farmroute's
        cap = math.floor(smallest * SCALE["demand"])
        load = [min(int(math.ceil(r.demand[i] * SCALE["demand"] - 1e-9)), cap)] if tanks else []
        kw = {"delivery": load} if tanks and r.material == "apply" else {"pickup": load} if tanks else {}
        for e in range(2):
            clients.append(pyvrp.Client(c0 + 2 * i + e, required=False, group=i, **kw))
    groups = [pyvrp.ClientGroup([2 * i, 2 * i + 1], required=True) for i in range(n)]
    types = []
    for k in range(m):
        kw: dict = {}
        if tanks:
            kw["capacity"] = [int(math.floor(r.capacity[k] * SCALE["demand"]))]
            kw["reload_depots"] = list(range(2 * m, c0))
        if r is not None and math.isfinite(r.shift_s[k]):
            kw["shift_duration"] = int(r.shift_s[k] * SCALE["time"])
        types.append(
            pyvrp.VehicleType(
                num_available=_days_needed(graph, k), start_depot=k, end_depot=m + k, profile=k, name=f"v{k}", **kw
            )
        )
    return pyvrp.ProblemData(locations, clients, depots, types, costs, durations, groups)


def solve_pyvrp(graph: TaskGraph, objective: str, stop, seed: int, precedence=None) -> SolveResult:
    from farmroute.plan.precedence import Precedence

    pyvrp = _import()
    deadline = deadline_of(stop)
    if precedence is not None:  # ordered on the sequences; the stops are placed afterwards
        precedence = Precedence.of(graph.base)
    data = _data(pyvrp, graph, objective)
    seconds = ORTOOLS_UNLIMITED_S if deadline is None else max(deadline - time.perf_counter(), 0.1)
    result = pyvrp.solve(data, pyvrp.stop.MaxRuntime(seconds), seed=seed, collect_stats=False, display=False)
    best = result.best
    if not best.is_feasible():
        warm = greedy_routes(graph, objective)
        record = fall_back("pyvrp", "greedy", f"PyVRP found no feasible solution in {seconds:.1f} s")
        return ordered(SolveResult(Plan.from_lists(warm), fallback=record), precedence, objective)
    routes: list[list] = [[] for _ in range(graph.n_vehicles)]
    for route in best.routes():
        k = route.vehicle_type()
        routes[k] += [divmod(a.idx, 2) for a in route if a.is_client()]
    details = {"pyvrp_cost": int(result.cost()), "time_limit_s": seconds}
    return ordered(SolveResult(Plan.from_lists(routes), stats=SolveStats(details=details)), precedence, objective)


register(
    "pyvrp",
    "PyVRP hybrid genetic search with reloads and shifts (reference; extra farmroute[pyvrp])",
    capabilities=("precedence", "resources", "speeds"),
)(solve_pyvrp)
