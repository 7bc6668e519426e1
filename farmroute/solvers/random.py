"""``random``: the papers' RA baseline — random order, random entrances, random split."""

from __future__ import annotations

import numpy as np

from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import ordered, register


def random_arrays(graph: TaskGraph, rng: np.random.Generator, size: int, lines: np.ndarray | None = None):
    """``size`` random plans as (order, entrance, vehicle) arrays of shape (size, N); with
    ``lines``, plans of just those line indices (shape (size, len(lines)))."""
    lines = np.arange(graph.n_lines) if lines is None else np.asarray(lines, dtype=np.int64)
    n, m = len(lines), graph.n_vehicles
    order = lines[np.argsort(rng.random((size, n)), axis=1)]
    entrance = rng.integers(0, 2, size=(size, n))
    cuts = np.sort(rng.integers(0, n + 1, size=(size, m - 1)), axis=1)
    pos = np.arange(n)
    vehicle = (pos[None, :, None] >= cuts[:, None, :]).sum(axis=2)  # block k between cuts
    return order, entrance, vehicle


@register(
    "random",
    "random order, entrances and split (the papers' RA baseline)",
    capabilities=("fixed_first", "precedence", "speeds"),
)
def solve_random(
    graph: TaskGraph, objective: str, stop, seed: int, fixed_first: dict | None = None, precedence=None
) -> SolveResult:
    rng = np.random.default_rng(seed)
    fixed = fixed_first or {}
    forced = {i for i, _ in fixed.values()}
    free = np.array([i for i in range(graph.n_lines) if i not in forced], dtype=np.int64)
    order, entrance, vehicle = random_arrays(graph, rng, 1, lines=free)
    routes = [[fixed[k]] if k in fixed else [] for k in range(graph.n_vehicles)]
    for i, e, k in zip(order[0].tolist(), entrance[0].tolist(), vehicle[0].tolist()):
        routes[k].append((i, e))
    return ordered(SolveResult(Plan.from_lists(routes)), precedence, objective, fixed_first)
