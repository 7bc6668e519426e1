"""``random``: the papers' RA baseline — random order, random entrances, random split."""

from __future__ import annotations

import numpy as np

from farmroute.plan.plan import Plan
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import register


def random_arrays(graph: TaskGraph, rng: np.random.Generator, size: int):
    """``size`` random plans as (order, entrance, vehicle) arrays of shape (size, N)."""
    n, m = graph.n_lines, graph.n_vehicles
    order = np.argsort(rng.random((size, n)), axis=1)
    entrance = rng.integers(0, 2, size=(size, n))
    cuts = np.sort(rng.integers(0, n + 1, size=(size, m - 1)), axis=1)
    pos = np.arange(n)
    vehicle = (pos[None, :, None] >= cuts[:, None, :]).sum(axis=2)  # block k between cuts
    return order, entrance, vehicle


@register("random", "random order, entrances and split (the papers' RA baseline)")
def solve_random(graph: TaskGraph, objective: str, stop, seed: int) -> Plan:
    rng = np.random.default_rng(seed)
    order, entrance, vehicle = random_arrays(graph, rng, 1)
    return Plan.from_arrays(order[0], entrance[0], vehicle[0], graph.n_vehicles)
