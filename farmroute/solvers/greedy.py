"""``greedy``: repeatedly append the (vehicle, line, entrance) that adds least to the objective.

For ``time`` the choice minimises the makespan after the step (so vehicles stay balanced), ties
broken by the added vehicle time. Every candidate step is scored at once in numpy.
"""

from __future__ import annotations

import numpy as np

from farmroute.plan.plan import Plan
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import register


def greedy_routes(graph: TaskGraph, objective: str, fixed_first: dict | None = None) -> list[list[tuple[int, int]]]:
    """Greedy construction; ``fixed_first`` maps vehicle → (line, entrance) forced as its first task."""
    n, m = graph.n_lines, graph.n_vehicles
    D, O, E, length = graph.D, graph.O, graph.E, graph.length_m
    vf, vw = graph.transfer_speed_mps, graph.work_speed_mps
    cf, cw = graph.transfer_fuel_lps, graph.work_fuel_lps
    routes: list[list[tuple[int, int]]] = [[] for _ in range(m)]
    free = np.ones(n, dtype=bool)
    last = np.full(m, -1)
    exit_e = np.zeros(m, dtype=np.int64)
    time_k = np.zeros(m)  # including the drive back to the end

    def append(k, j, b):
        nonlocal time_k
        if last[k] < 0:
            ds = O[k, j, b] + E[k, j, 1 - b]
        else:
            ds = D[last[k], j, exit_e[k], b] + E[k, j, 1 - b] - E[k, last[k], exit_e[k]]
        time_k[k] += ds / vf[k] + length[j] / vw[k]
        routes[k].append((int(j), int(b)))
        free[j] = False
        last[k], exit_e[k] = j, 1 - b

    for k, (j, b) in (fixed_first or {}).items():
        append(k, j, b)
    ks = np.arange(m)
    while free.any():
        cand = np.flatnonzero(free)
        has = last >= 0
        li = np.where(has, last, 0)
        from_last = D[li[:, None], cand[None, :], exit_e[:, None], :]  # (M, C, 2)
        leg = np.where(has[:, None, None], from_last, O[:, cand, :])
        back_old = np.where(has, E[ks, li, exit_e], 0.0)
        ds = leg + E[:, cand, :][:, :, ::-1] - back_old[:, None, None]
        dt = ds / vf[:, None, None] + length[cand][None, :, None] / vw[:, None, None]
        if objective == "distance":
            primary, secondary = ds, dt
        elif objective == "fuel":
            primary = (
                cf[:, None, None] * ds / vf[:, None, None]
                + cw[:, None, None] * length[cand][None, :, None] / vw[:, None, None]
            )
            secondary = ds
        else:  # time: the makespan after the step, then the added time
            others = np.array([np.max(np.delete(time_k, k)) if m > 1 else 0.0 for k in range(m)])
            primary = np.maximum(time_k[:, None, None] + dt, others[:, None, None])
            secondary = dt
        flat = np.lexsort((secondary.ravel(), np.round(primary.ravel(), 9)))[0]
        k, c, b = np.unravel_index(flat, primary.shape)
        append(int(k), int(cand[c]), int(b))
    return routes


@register("greedy", "cheapest insertion at the route ends (quick default)", capabilities=("fixed_first",))
def solve_greedy(graph: TaskGraph, objective: str, stop, seed: int, fixed_first: dict | None = None) -> Plan:
    return Plan.from_lists(greedy_routes(graph, objective, fixed_first))
