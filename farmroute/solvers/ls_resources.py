"""``ls`` with tanks and shifts: a local search whose moves are scored with the service stops
and day breaks placed (farmroute.plan.stops).

The sequence search of :mod:`farmroute.solvers.ls` prices only the legs between tasks; with
tanks the best sequence also brings a vehicle near a service point when its tank runs low, and
with shifts near home when its day ends. This phase starts from the sequence search's plan and
tries random moves — a task moved to another place (either direction), two tasks swapped, a
task's direction flipped, two vehicles trading routes, a stretch reversed — each scored by the split of the routes it
changes (a route's value: its best stops for the objective; the plan's: their sum, the largest
for the makespan), keeping a move when the plan gets better; after many moves without gain it
perturbs the best plan (a few random relocations) and climbs again. Route values are cached.
"""

from __future__ import annotations

import math
import time

import numpy as np

from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import Deadlock, Precedence
from farmroute.plan.stops import Infeasible, split_route
from farmroute.problem.task_graph import TaskGraph

SEARCH_LABELS = 8  # labels per gap and day in the search's splits (the final placement keeps more)
DEFAULT_MOVES = 3000  # moves tried without a time limit
STALL_MOVES = 15  # × tasks: moves without gain before a perturbation


class ResourceSearch:
    """Routes with their split values; :meth:`step` tries one random move."""

    def __init__(self, graph: TaskGraph, objective: str, routes, seed: int, fixed_first: dict | None = None):
        self.g, self.objective = graph, objective
        self.time = Objective.of(objective) is Objective.TIME
        self.rng = np.random.default_rng(seed)
        self.fixed = set((fixed_first or {}).keys())  # vehicles whose first task stays
        self.prec = Precedence.of(graph)
        self.cache: dict = {}
        self.routes = [list(r) for r in routes]
        self.vals = [self.value(k, r) for k, r in enumerate(self.routes)]
        self.cost = self.total(self.vals)
        self.best_routes, self.best_cost = [list(r) for r in self.routes], self.cost
        self.n = sum(len(r) for r in self.routes)

    def value(self, k: int, route) -> float:
        key = (k, tuple(route))
        if key not in self.cache:
            try:
                self.cache[key] = split_route(self.g, k, route, self.objective, labels=SEARCH_LABELS)[1]
            except Infeasible:
                self.cache[key] = math.inf
        return self.cache[key]

    def total(self, vals) -> float:
        return max(vals) + 1e-6 * sum(vals) if self.time else sum(vals)

    def _movable(self, k: int) -> range:
        return range(1 if k in self.fixed else 0, len(self.routes[k]))

    def _random_task(self):
        ks = [k for k in range(len(self.routes)) if len(self._movable(k))]
        if not ks:
            return None
        k = int(self.rng.choice(ks))
        return k, int(self.rng.choice(self._movable(k)))

    def _candidate(self) -> dict | None:
        """Changed routes of one random move, {vehicle: route}."""
        got = self._random_task()
        if got is None:
            return None
        k, p = got
        r = self.routes
        kind = int(self.rng.integers(5))
        if kind == 0:  # relocate, either direction
            k2 = int(self.rng.integers(len(r)))
            src = list(r[k])
            i, e = src.pop(p)
            dst = src if k2 == k else list(r[k2])
            lo = 1 if k2 in self.fixed and dst else 0
            at = int(self.rng.integers(lo, len(dst) + 1))
            dst.insert(at, (i, int(self.rng.integers(2))))
            return {k: src} if k2 == k else {k: src, k2: dst}
        if kind == 1:  # swap with another task
            other = self._random_task()
            if other is None or other == (k, p):
                return None
            k2, p2 = other
            a, b = list(r[k]), (list(r[k2]) if k2 != k else None)
            if b is None:
                a[p], a[p2] = a[p2], a[p]
                return {k: a}
            a[p], b[p2] = b[p2], a[p]
            return {k: a, k2: b}
        if kind == 2:  # flip a direction
            a = list(r[k])
            i, e = a[p]
            a[p] = (i, 1 - e)
            return {k: a}
        if kind == 3:  # two vehicles trade their routes (a vehicle with a fixed first task keeps it)
            k2 = int(self.rng.integers(len(r)))
            if k2 == k or k in self.fixed or k2 in self.fixed:
                return None
            return {k: list(r[k2]), k2: list(r[k])}
        q = int(self.rng.choice(self._movable(k)))  # reverse a stretch
        lo, hi = min(p, q), max(p, q)
        a = list(r[k])
        a[lo : hi + 1] = [(i, 1 - e) for i, e in reversed(a[lo : hi + 1])]
        return {k: a}

    def _drivable(self, routes) -> bool:
        if not self.prec.any:
            return True
        try:
            return self.prec.repair(Plan.from_lists(routes)).routes == Plan.from_lists(routes).routes
        except Deadlock:  # pragma: no cover - repair orders every plan
            return False

    def step(self) -> bool:
        change = self._candidate()
        if not change:
            return False
        vals = list(self.vals)
        for k, route in change.items():
            vals[k] = self.value(k, route)
        cost = self.total(vals)
        if not cost < self.cost - 1e-9:
            return False
        routes = [change.get(k, r) for k, r in enumerate(self.routes)]
        if not self._drivable(routes):
            return False
        self.routes, self.vals, self.cost = routes, vals, cost
        if cost < self.best_cost - 1e-9:
            self.best_routes, self.best_cost = [list(x) for x in routes], cost
        return True

    def perturb(self, moves: int = 3) -> None:
        """From the best plan, a few random relocations kept whatever they cost."""
        self.routes = [list(r) for r in self.best_routes]
        for _ in range(moves):
            change = self._candidate()
            if change:
                routes = [change.get(k, r) for k, r in enumerate(self.routes)]
                if self._drivable(routes):
                    self.routes = routes
        self.vals = [self.value(k, r) for k, r in enumerate(self.routes)]
        self.cost = self.total(self.vals)

    def run(self, deadline: float | None, moves: int = DEFAULT_MOVES) -> tuple[list, dict]:
        stall, tried = 0, 0
        while (time.perf_counter() < deadline) if deadline is not None else (tried < moves):
            tried += 1
            if self.step():
                stall = 0
            else:
                stall += 1
                if stall > STALL_MOVES * max(self.n, 1):
                    self.perturb()
                    stall = 0
        return self.best_routes, {"resource_moves": tried, "resource_objective": self.best_cost}
