"""Precedence between a plot's lines and its headland rounds, and the waits it causes.

With ``headland: last`` a plot's rounds start only after every line of that plot has ended,
whoever worked it; with ``first`` its lines start only after its rounds have ended; ``any`` and
``skip`` order nothing. A vehicle whose next task must wait stands at its entrance until it may
start: waiting counts in its time (not in its distance, and burns no fuel: the engine is off).

:func:`schedule` gives every task's start (the plan's clock, waits included) or raises
:class:`Deadlock` when routes wait on each other in a circle (a round before its own plot's line
on one route, say). :meth:`Precedence.repair` turns any plan into one that can be driven, moving
waiting tasks later in their routes: after the last task of their own route they wait for, then,
while routes still wait in a circle, to the end of a route.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from farmroute.plan.costs import leg_s
from farmroute.plan.plan import Plan, PlanError
from farmroute.problem.task_graph import TaskGraph

RELOCATE_TRIES = 300  # places tried for the rounds when ordering for the makespan


def fixed_tasks(fixed_first: dict | None) -> frozenset:
    """The (task, entrance) pairs forced as vehicles' first tasks (vehicle → (task, entrance),
    replanning): what ``repair`` and ``order`` leave in place."""
    return frozenset((int(j), int(e)) for j, e in (fixed_first or {}).values())


class Deadlock(PlanError):
    """The routes wait on each other in a circle: the plan cannot be driven."""


@dataclass(frozen=True)
class Precedence:
    """Task groups: ``member[i]`` the group task ``i`` belongs to (the tasks others wait for, -1
    none), ``waits_on[i]`` the group it waits for (-1 none); a group is finished when all of its
    members are."""

    member: np.ndarray  # (N,) int
    waits_on: np.ndarray  # (N,) int
    n_groups: int
    graph_ref: weakref.ref | None = field(default=None, repr=False, compare=False)  # not kept alive by the cache

    @property
    def graph(self) -> TaskGraph | None:
        return None if self.graph_ref is None else self.graph_ref()

    @classmethod
    def of(cls, graph: TaskGraph) -> Precedence:
        """The graph's groups, made once per graph (the evaluator asks on every call)."""
        found = _MADE.get(graph)
        if found is None:
            found = _MADE[graph] = cls._make(graph)
        return found

    @classmethod
    def _make(cls, graph: TaskGraph) -> Precedence:
        n = graph.n_lines
        member, waits_on = np.full(n, -1), np.full(n, -1)
        if not graph.has_precedence:
            return cls(member, waits_on, 0, weakref.ref(graph))
        head = graph.is_headland
        first_go = ~head if graph.headland == "last" else head  # the group waited for
        plots = sorted(set(graph.line_plot))
        index = {p: g for g, p in enumerate(plots)}
        group = np.array([index[p] for p in graph.line_plot])
        has = np.zeros(len(plots), bool)
        has[group[first_go]] = True
        member[first_go] = group[first_go]
        wait = ~first_go & has[group]
        waits_on[wait] = group[wait]
        return cls(member, waits_on, len(plots), weakref.ref(graph))

    @property
    def any(self) -> bool:
        return bool((self.waits_on >= 0).any())

    def repair(self, plan: Plan, keep: frozenset = frozenset()) -> Plan:
        """A plan that can be driven: waiting tasks moved after the members of their group on
        their own route, then (while routes wait in a circle) to the end of a blocked route; a
        task in ``keep`` (a vehicle's fixed first task) stays where it is."""
        if not self.any:
            return plan
        routes = [self._after_own(list(r), keep) for r in plan.routes]
        for _ in range(sum(len(r) for r in routes) ** 2 + 1):  # each move undoes an inversion
            blocked = self._blocked(routes, keep)
            if blocked is None:
                return Plan.from_lists(routes)
            k, pos = blocked
            routes[k].append(routes[k].pop(pos))
        raise Deadlock("the routes could not be ordered for the headland precedence")  # pragma: no cover

    def order(
        self,
        plan: Plan,
        objective: str,
        budget: int = RELOCATE_TRIES,
        keep: frozenset = frozenset(),
        alternatives: tuple[Plan, ...] = (),
    ) -> Plan:
        """The plan ordered for the precedence, as good as ``budget_s`` allows for ``objective``:
        the better of the plan repaired in place and the rounds moved next to the line that
        finishes (``first``: starts) their plot, then (the makespan) each round moved to where
        the evaluator, waits included, finds it best, trying at most ``budget`` places (a count,
        not a time: the same plan on any machine). ``alternatives``: other plans for the same
        graph (the solver's start, say), ordered the same way and kept if better. Tasks in
        ``keep`` (vehicles' fixed first tasks) are not moved."""
        from farmroute.plan.evaluate import evaluate
        from farmroute.plan.objective import Objective

        if not self.any:
            return plan
        assert self.graph is not None
        value = lambda p: evaluate(self.graph, p, objective).objective(objective)  # noqa: E731
        best, best_val = plan, np.inf
        for cand in (plan, *alternatives):  # e.g. a solver's start: ordered, it may do better
            for p in self._orderings(cand, keep):
                v = value(p)
                if v < best_val:
                    best, best_val = p, v
        if Objective.of(objective) is Objective.TIME:
            best = self._relocate(best, value, budget, keep)
        return best

    def _orderings(self, plan: Plan, keep: frozenset) -> list[Plan]:
        """The plan repaired in place, and with its rounds attached to the line ending their plot."""
        repaired = self.repair(plan, keep)
        out = [repaired]
        try:
            out.append(self.repair(self._attach(repaired, keep), keep))
        except Deadlock:  # pragma: no cover - attaching never creates a circle
            pass
        return out

    def _rounds(self) -> np.ndarray:
        assert self.graph is not None
        return self.graph.is_headland

    def _attach(self, plan: Plan, keep: frozenset = frozenset()) -> Plan:
        """Every plot's rounds moved, in their order, right after the line that ends its plot's
        lines (``first``: right before the line that starts them) on that line's route."""
        g = self.graph
        assert g is not None
        sched = schedule(g, plan, precedence=self)
        rounds = self._rounds()
        last = g.headland == "last"
        key: dict[str, tuple] = {}  # plot -> (time, vehicle, line) of the line that ends / starts it
        for k, r in enumerate(plan.routes):
            for p, (i, _) in enumerate(r):
                if rounds[i]:
                    continue
                t = sched.start_s[k][p] + (g.length_m[i] / g.work_speed_mps[k] if last else 0.0)
                plot = g.line_plot[i]
                if plot not in key or (t > key[plot][0] if last else t < key[plot][0]):
                    key[plot] = (t, k, i)
        moved: dict[str, list] = {}
        routes = []
        for r in plan.routes:
            kept = []
            for i, e in r:
                if rounds[i] and g.line_plot[i] in key and (i, e) not in keep:
                    moved.setdefault(g.line_plot[i], []).append((i, e))
                else:
                    kept.append((i, e))
            routes.append(kept)
        for plot, tasks in moved.items():
            _, k, line = key[plot]
            at = next(p for p, (i, _) in enumerate(routes[k]) if i == line)
            routes[k][at + 1 if last else at : at + 1 if last else at] = tasks
        return Plan.from_lists(routes)

    def _relocate(self, plan: Plan, value, budget: int, keep: frozenset = frozenset()) -> Plan:
        """Each round in turn moved to the best place found, on any route, just after a task of
        its own plot or at the route's end, by the evaluator's value (waits included)."""
        g = self.graph
        assert g is not None
        rounds = self._rounds()
        best, best_val = plan, value(plan)
        tries = 0
        improved = True
        while improved and tries < budget:
            improved = False
            for task in [t for r in best.routes for t in r if rounds[t[0]] and t not in keep]:
                if tries >= budget:
                    break
                routes = [[t for t in r if t != task] for r in best.routes]
                plot = g.line_plot[task[0]]
                for k, r in enumerate(routes):
                    spots = [p + 1 for p, (i, _) in enumerate(r) if g.line_plot[i] == plot] + [len(r)]
                    if r and r[0] in keep:
                        spots = [at for at in spots if at > 0]
                    for at in sorted(set(spots)):
                        tries += 1
                        cand = [list(x) for x in routes]
                        cand[k].insert(at, task)
                        try:
                            p = self.repair(Plan.from_lists(cand), keep)
                        except Deadlock:  # pragma: no cover
                            continue
                        v = value(p)
                        if v < best_val - 1e-9:
                            best, best_val, improved = p, v, True
        return best

    def _after_own(self, route: list, keep: frozenset = frozenset()) -> list:
        """Each waiting task moved to just after the last member of its group on the same route."""
        for i, e in [t for t in route if self.waits_on[t[0]] >= 0 and t not in keep]:
            g = self.waits_on[i]
            at = route.index((i, e))
            later = [p for p in range(at + 1, len(route)) if self.member[route[p][0]] == g]
            if later:
                route.insert(later[-1], route.pop(at))
        return route

    def _blocked(self, routes: list[list], keep: frozenset = frozenset()) -> tuple[int, int] | None:
        """(vehicle, position) of a waiting task to move when the routes deadlock, else None."""
        pos, left = self._advance(routes)
        if not left.any():
            return None
        # a blocked head with a task others may wait for behind it (one exists: the unfinished
        # members lie behind blocked heads); moved to the end, it passes that task
        for k, r in enumerate(routes):
            if pos[k] < len(r) and r[pos[k]] not in keep and any(self.member[i] >= 0 for i, _ in r[pos[k] + 1 :]):
                return k, pos[k]
        raise Deadlock("every blocked route waits with nothing behind it")  # pragma: no cover - see above

    def _advance(self, routes: list[list]) -> tuple[list[int], np.ndarray]:
        """How far each route gets in order of readiness (no times): positions and the unfinished
        count of each group."""
        left = np.bincount(self.member[self.member >= 0], minlength=self.n_groups)
        pos = [0] * len(routes)
        moved = True
        while moved:
            moved = False
            for k, r in enumerate(routes):
                while pos[k] < len(r):
                    i = r[pos[k]][0]
                    g = self.waits_on[i]
                    if g >= 0 and left[g] > 0:
                        break
                    if self.member[i] >= 0:
                        left[self.member[i]] -= 1
                    pos[k] += 1
                    moved = True
        stuck = np.array([pos[k] < len(r) for k, r in enumerate(routes)])
        return pos, stuck


_MADE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # task graph -> its Precedence


@dataclass(frozen=True)
class Schedule:
    """When each vehicle starts each task's work and how long it waited before it (the plan's
    clock, seconds), and each vehicle's total wait."""

    start_s: tuple[np.ndarray, ...]  # per vehicle, per position
    wait_s: tuple[np.ndarray, ...]
    total_wait_s: np.ndarray  # (M,)


def schedule(graph: TaskGraph, plan: Plan, start_s: float = 0.0, precedence: Precedence | None = None) -> Schedule:
    """Every task's start with the waits its precedence causes (all vehicles set off at
    ``start_s``); :class:`Deadlock` when the routes wait on each other in a circle."""
    prec = precedence if precedence is not None else Precedence.of(graph)
    vw = graph.work_speed_mps
    m = graph.n_vehicles
    routes = plan.routes
    starts = [np.zeros(len(r)) for r in routes]
    waits = [np.zeros(len(r)) for r in routes]
    left = np.bincount(prec.member[prec.member >= 0], minlength=prec.n_groups)
    done_s = np.full(max(prec.n_groups, 1), -np.inf)
    clock = np.full(m, float(start_s))
    pos = [0] * m
    moved = True
    while moved:
        moved = False
        for k, r in enumerate(routes):
            while pos[k] < len(r):
                p = pos[k]
                i, e = r[p]
                g = prec.waits_on[i]
                if g >= 0 and left[g] > 0:
                    break
                arrive = clock[k] + leg_s(graph, k, (r[p - 1][0], 1 - r[p - 1][1]) if p else None, (i, e))
                begin = max(arrive, done_s[g]) if g >= 0 else arrive
                starts[k][p], waits[k][p] = begin, begin - arrive
                clock[k] = begin + graph.length_m[i] / vw[k]
                if prec.member[i] >= 0:
                    left[prec.member[i]] -= 1
                    done_s[prec.member[i]] = max(done_s[prec.member[i]], clock[k])
                pos[k] += 1
                moved = True
    stuck = [graph.vehicles[k].name for k, r in enumerate(routes) if pos[k] < len(r)]
    if stuck:
        raise Deadlock(
            f"vehicles {', '.join(stuck)} wait for each other's lines before their headland rounds "
            f"(headland: {graph.headland})"
        )
    return Schedule(tuple(starts), tuple(waits), np.array([w.sum() for w in waits]))
