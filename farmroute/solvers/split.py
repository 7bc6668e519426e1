"""A balanced start for the makespan on large farms: one tour of every line (the greedy by whole
plots for distance), cut into one stretch per vehicle so that the longest vehicle time is as
short as the cuts allow — route first, cluster second (Beasley's tour splitting, here for the
makespan with vehicles of different speeds: the smallest makespan T at which the vehicles,
taken in a given order, each working the longest stretch of the tour it can finish within T,
cover the whole tour; T by bisection).
"""

from __future__ import annotations

import numpy as np

from farmroute.plan.costs import between_legs, end_legs
from farmroute.problem.task_graph import TaskGraph

BISECTIONS = 40


def _vehicle_times(graph: TaskGraph, lines: np.ndarray, ents: np.ndarray):
    """Per vehicle: seconds from its start to each tour line, cumulative seconds along the tour
    (transfer legs and work), and seconds from each tour line back to its end."""
    m, n = graph.n_vehicles, len(lines)
    if graph.times is None:  # every transfer metre at the vehicle's transfer speed
        unit = 1.0 / graph.transfer_speed_mps
        tables = [(graph.D, graph.O, graph.E, unit[k]) for k in range(m)]
    else:
        tt = graph.travel
        tables = [(tt.D_s[int(tt.profile[k])], tt.O_s, tt.E_s, 1.0) for k in range(m)]
    work = graph.length_m[lines]
    out = []
    for k, (D, O, E, u) in enumerate(tables):
        legs = between_legs(D, lines, ents) * u if n > 1 else np.zeros(0)
        along = np.concatenate([[0.0], np.cumsum(legs)])  # transfer from tour line 0 to line j
        worked = np.concatenate([[0.0], np.cumsum(work / graph.work_speed_mps[k])])
        start = O[k, lines, ents] * u
        back = end_legs(E, k, lines, ents) * u
        out.append((start, along, worked, back))
    return out


def _cuts(times, order, T: float, n: int):
    """Stretches (first, last) per vehicle of ``order`` at makespan T, or None if they do not
    cover the tour."""
    i, cuts = 0, {}
    for k in order:
        if i >= n:
            break
        start, along, worked, back = times[k]
        t = start[i] + (along[i:n] - along[i]) + (worked[i + 1 : n + 1] - worked[i]) + back[i:]
        fits = np.flatnonzero(t <= T)
        if not len(fits):
            continue  # this vehicle cannot even take the next line within T
        j = i + int(fits[-1])
        cuts[k] = (i, j)
        i = j + 1
    return cuts if i >= n else None


def split_tour(graph: TaskGraph, tour: list[tuple[int, int]], order) -> list[list[tuple[int, int]]]:
    """The tour cut for the least makespan with the vehicles taking stretches in ``order``."""
    n = len(tour)
    lines = np.array([i for i, _ in tour], dtype=np.int64)
    ents = np.array([e for _, e in tour], dtype=np.int64)
    times = _vehicle_times(graph, lines, ents)
    lo, hi = 0.0, max(float(t[0][0] + t[1][-1] + t[2][-1] + t[3][-1]) for t in times)
    best = _cuts(times, order, hi, n)
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        cuts = _cuts(times, order, mid, n)
        if cuts is None:
            lo = mid
        else:
            hi, best = mid, cuts
    routes: list[list[tuple[int, int]]] = [[] for _ in range(graph.n_vehicles)]
    for k, (a, b) in (best or {}).items():
        routes[k] = tour[a : b + 1]
    if best is None:  # cannot happen (at hi the first vehicle takes everything), kept safe
        routes[order[0]] = list(tour)
    return routes


def balanced_starts(graph: TaskGraph, tour: list[tuple[int, int]]) -> list[list[list[tuple[int, int]]]]:
    """The tour split with the vehicles in three orders: as listed, fastest first, slowest first
    (by working speed)."""
    m = graph.n_vehicles
    speed = graph.work_speed_mps
    orders = [list(range(m)), list(np.argsort(-speed, kind="stable")), list(np.argsort(speed, kind="stable"))]
    seen, out = set(), []
    for order in orders:
        key = tuple(int(k) for k in order)
        if key not in seen:
            seen.add(key)
            out.append(split_tour(graph, tour, [int(k) for k in order]))
    return out
