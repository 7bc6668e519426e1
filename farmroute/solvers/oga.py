"""OGA — the Ordered Genetic Algorithm of the OGA paper (the papers' baseline), and ``ga``.

Chromosome: a permutation of all lines with an entrance bit each, cut into M vehicle routes.
One generation makes every child in this order (docs/OGA.md): roulette crossover (route-wise,
order-preserving) or a roulette copy, move, exchange, entrance inversion, reversal,
intra-group sorting, greedy path strategy; then the whole population is evaluated at once
(numpy) and replaced by the children, with elitism. ``ga`` is the same without inversion,
sorting and greedy entrances (the OGA paper's ablation baseline).

Forced first tasks (replanning: a vehicle finishes the line it is in) stay out of the
chromosome: the operators work on the other lines, and every evaluation puts each vehicle's
forced task in front of its route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from farmroute.plan.evaluate import evaluate_population
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult, SolveStats
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import ordered, register
from farmroute.solvers.random import random_arrays

Route = list  # of (line, entrance) tuples


@dataclass(frozen=True)
class OGAParams:
    population: int = 200
    generations: int = 200
    p_crossover: float = 0.6
    p_move: float = 0.6
    p_exchange: float = 0.5
    p_inversion: float = 0.5
    p_reversal: float = 0.5
    p_sorting: float = 0.8
    p_greedy: float = 0.8
    ordered: bool = True  # False: the plain GA (no inversion, sorting, greedy entrances)


class _Population:
    """Individuals as arrays (P, N): line at each position, its entrance, its vehicle (blocks)."""

    def __init__(self, order, ent, veh, m):
        self.order, self.ent, self.veh, self.m = order, ent, veh, m
        self.bounds = np.stack([np.searchsorted(v, np.arange(m + 1)) for v in veh])

    def routes(self, p: int) -> list[Route]:
        o, e, b = self.order[p].tolist(), self.ent[p].tolist(), self.bounds[p].tolist()
        return [list(zip(o[b[k] : b[k + 1]], e[b[k] : b[k + 1]])) for k in range(self.m)]

    @classmethod
    def from_routes(cls, children: list[list[Route]], m: int) -> _Population:
        order = np.array([[i for r in c for i, _ in r] for c in children], dtype=np.int64)
        ent = np.array([[e for r in c for _, e in r] for c in children], dtype=np.int64)
        veh = np.array([[k for k, r in enumerate(c) for _ in r] for c in children], dtype=np.int64)
        return cls(order, ent, veh, m)


class OGA:
    def __init__(self, graph: TaskGraph, objective: str, params: OGAParams, seed: int, fixed_first: dict | None = None):
        self.g, self.objective, self.params = graph, objective, params
        self.rng = np.random.default_rng(seed)
        self.m = graph.n_vehicles
        plots = {p: k for k, p in enumerate(dict.fromkeys(graph.line_plot))}
        self.plot_of = [plots[p] for p in graph.line_plot]
        fixed = sorted((int(k), int(i), int(e)) for k, (i, e) in (fixed_first or {}).items())
        # the forced first tasks, as a prefix put before every individual's positions
        self.pre_veh = np.array([k for k, _, _ in fixed], dtype=np.int64)
        self.pre_order = np.array([i for _, i, _ in fixed], dtype=np.int64)
        self.pre_ent = np.array([e for _, _, e in fixed], dtype=np.int64)
        self.fix_line = np.full(self.m, -1, dtype=np.int64)
        self.fix_exit = np.zeros(self.m, dtype=np.int64)
        self.fix_line[self.pre_veh] = self.pre_order
        self.fix_exit[self.pre_veh] = 1 - self.pre_ent
        forced = set(self.pre_order.tolist())
        self.free = np.array([i for i in range(graph.n_lines) if i not in forced], dtype=np.int64)
        self.n = len(self.free)

    def _with_prefix(self, order, ent, veh):
        """Population arrays with the forced first tasks in front (each vehicle's route starts with its own)."""
        if len(self.pre_order) == 0:
            return order, ent, veh
        p = len(order)

        def tile(a):
            return np.broadcast_to(a, (p, len(a)))

        return (
            np.concatenate([tile(self.pre_order), order], axis=1),
            np.concatenate([tile(self.pre_ent), ent], axis=1),
            np.concatenate([tile(self.pre_veh), veh], axis=1),
        )

    # ---- operators (on one child, a list of M routes) ----
    def crossover(self, a: list[Route], b: list[Route]) -> list[Route]:
        rng = self.rng
        parents = [[list(r) for r in a], [list(r) for r in b]]
        child: list[Route] = [[] for _ in range(self.m)]
        for k in rng.permutation(self.m):
            src = int(rng.integers(2))
            child[k] = parents[src][k]
            taken = {i for i, _ in child[k]}
            other = parents[1 - src]
            for j in range(self.m):
                if other[j]:
                    other[j] = [x for x in other[j] if x[0] not in taken]
        have = {i for r in child for i, _ in r}
        missing = [x for x in (y for r in a for y in r) if x[0] not in have]
        for x in missing:
            k = int(rng.integers(self.m))
            child[k].insert(int(rng.integers(len(child[k]) + 1)), x)
        return child

    def move(self, c: list[Route]) -> None:
        if self.m < 2:
            return
        src = [k for k in range(self.m) if c[k]]
        if not src:
            return
        a = src[int(self.rng.integers(len(src)))]
        b = int(self.rng.integers(self.m - 1))
        b += b >= a
        x = c[a].pop(int(self.rng.integers(len(c[a]))))
        c[b].insert(int(self.rng.integers(len(c[b]) + 1)), x)

    def exchange(self, c: list[Route]) -> None:
        ks = [k for k in range(self.m) if c[k]]
        if len(ks) < 2:
            return
        pos = [int(self.rng.integers(len(c[k]))) for k in ks]
        items = [c[k][p] for k, p in zip(ks, pos)]
        perm = self.rng.permutation(len(items))
        for (k, p), q in zip(zip(ks, pos), perm):
            c[k][p] = items[q]

    def inversion(self, c: list[Route]) -> None:
        ks = [k for k in range(self.m) if c[k]]
        if not ks:
            return
        k = ks[int(self.rng.integers(len(ks)))]
        e = 1 - c[k][0][1]
        c[k] = [(i, e) for i, _ in c[k]]

    def reversal(self, c: list[Route]) -> None:
        ks = [k for k in range(self.m) if len(c[k]) >= 2]
        if not ks:
            return
        k = ks[int(self.rng.integers(len(ks)))]
        n = len(c[k])
        i = int(self.rng.integers(n - 1))
        j = int(self.rng.integers(i + 1, n))
        c[k][i : j + 1] = c[k][i : j + 1][::-1]

    def sorting(self, c: list[Route]) -> None:
        plot_of = self.plot_of
        for k in range(self.m):
            r = c[k]
            out, s = [], 0
            while s < len(r):
                t = s
                while t + 1 < len(r) and plot_of[r[t + 1][0]] == plot_of[r[s][0]]:
                    t += 1
                e0 = r[s][1]
                out.extend((i, e0 ^ (q & 1)) for q, i in enumerate(sorted(i for i, _ in r[s : t + 1])))
                s = t + 1
            c[k] = out

    def greedy_entrances(self, pop: _Population, rows: np.ndarray) -> None:
        """Greedy path strategy on the chosen rows, vectorised over them (in place)."""
        if len(rows) == 0:
            return
        g = self.g
        o, v = pop.order[rows], pop.veh[rows]
        e = pop.ent[rows]
        exit_prev = np.zeros(len(rows), dtype=np.int64)
        for n in range(self.n):
            first = np.ones(len(rows), dtype=bool) if n == 0 else v[:, n] != v[:, n - 1]
            k = v[:, n]
            fixed = self.fix_line[k] >= 0  # a vehicle's first free line follows its forced task
            from_start = np.where(
                fixed[:, None], g.D[np.maximum(self.fix_line[k], 0), o[:, n], self.fix_exit[k], :], g.O[k, o[:, n], :]
            )
            cost = np.where(first[:, None], from_start, g.D[o[:, n - 1] if n else o[:, n], o[:, n], exit_prev, :])
            e[:, n] = np.argmin(cost, axis=1)
            exit_prev = 1 - e[:, n]
        pop.ent[rows] = e

    # ---- the generation loop ----
    def fitness(self, pop: _Population) -> np.ndarray:
        order, ent, veh = self._with_prefix(pop.order, pop.ent, pop.veh)
        return evaluate_population(self.g, order, ent, veh).objective(self.objective)

    def run(self, stop, progress=None) -> tuple[Plan, list[float]]:
        """The best plan and the best objective after each generation (the first: the initial
        population's)."""
        par, rng = self.params, self.rng
        if self.n == 0:  # only forced tasks: nothing to search
            return Plan.from_arrays(self.pre_order, self.pre_ent, self.pre_veh, self.m), []
        pop = _Population(*random_arrays(self.g, rng, par.population, lines=self.free), self.m)
        obj = self.fitness(pop)
        best_i = int(np.argmin(obj))
        best = (pop.order[best_i].copy(), pop.ent[best_i].copy(), pop.veh[best_i].copy(), float(obj[best_i]))
        curve = [best[3]]
        for gen in range(par.generations):
            if stop(best[3]):
                break
            fit = 1.0 / np.maximum(obj, 1e-12)
            prob = fit / fit.sum()
            children = []
            for _ in range(par.population):
                if rng.random() < par.p_crossover:
                    a, b = rng.choice(par.population, size=2, p=prob)
                    c = self.crossover(pop.routes(int(a)), pop.routes(int(b)))
                else:
                    c = pop.routes(int(rng.choice(par.population, p=prob)))
                if rng.random() < par.p_move:
                    self.move(c)
                if rng.random() < par.p_exchange:
                    self.exchange(c)
                if par.ordered and rng.random() < par.p_inversion:
                    self.inversion(c)
                if rng.random() < par.p_reversal:
                    self.reversal(c)
                if par.ordered and rng.random() < par.p_sorting:
                    self.sorting(c)
                children.append(c)
            new = _Population.from_routes(children, self.m)
            if par.ordered:
                self.greedy_entrances(new, np.flatnonzero(rng.random(par.population) < par.p_greedy))
            new_obj = self.fitness(new)
            if new_obj.min() >= best[3]:  # elitism: the previous best replaces the worst child
                w = int(np.argmax(new_obj))
                new.order[w], new.ent[w], new.veh[w] = best[0], best[1], best[2]
                new.bounds[w] = np.searchsorted(best[2], np.arange(self.m + 1))
                new_obj[w] = best[3]
            pop, obj = new, new_obj
            i = int(np.argmin(obj))
            if obj[i] < best[3]:
                best = (pop.order[i].copy(), pop.ent[i].copy(), pop.veh[i].copy(), float(obj[i]))
            curve.append(best[3])
            if progress is not None:
                progress(gen + 1, par.generations, best[3])
        order, ent, veh = self._with_prefix(best[0][None], best[1][None], best[2][None])
        return Plan.from_arrays(order[0], ent[0], veh[0], self.m), curve


def run_oga(
    graph: TaskGraph,
    objective: str,
    stop,
    seed: int,
    params: OGAParams | None = None,
    progress=None,
    fixed_first: dict | None = None,
) -> SolveResult:
    """OGA (or GA, ``params.ordered=False``) from a random population; stats: the convergence
    curve and the generations run."""
    plan, curve = OGA(graph, objective, params or OGAParams(), seed, fixed_first).run(stop, progress)
    return SolveResult(plan, stats=SolveStats(convergence=tuple(curve), iterations=max(len(curve) - 1, 0)))


def _params(params: dict | None, ordered: bool) -> OGAParams:
    """OGAParams from ``solve(params=...)`` (e.g. ``{"population": 100, "generations": 100}``)."""
    from dataclasses import fields

    known = {f.name for f in fields(OGAParams)} - {"ordered"}
    unknown = sorted(set(params or {}) - known)
    if unknown:
        raise ValueError(f"unknown OGA parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return OGAParams(**{**(params or {}), "ordered": ordered})


@register(
    "oga",
    "ordered genetic algorithm (the papers' baseline), 200 x 200",
    capabilities=("fixed_first", "params", "progress", "precedence", "speeds"),
)
def solve_oga(
    graph: TaskGraph,
    objective: str,
    stop,
    seed: int,
    progress=None,
    fixed_first: dict | None = None,
    params: dict | None = None,
    precedence=None,
) -> Plan:
    return ordered(
        run_oga(graph, objective, stop, seed, _params(params, True), progress, fixed_first),
        precedence,
        objective,
        fixed_first,
    )


@register(
    "ga",
    "genetic algorithm without ordering operators (the OGA paper's ablation)",
    capabilities=("fixed_first", "params", "progress", "precedence", "speeds"),
)
def solve_ga(
    graph: TaskGraph,
    objective: str,
    stop,
    seed: int,
    progress=None,
    fixed_first: dict | None = None,
    params: dict | None = None,
    precedence=None,
) -> Plan:
    return ordered(
        run_oga(graph, objective, stop, seed, _params(params, False), progress, fixed_first),
        precedence,
        objective,
        fixed_first,
    )
