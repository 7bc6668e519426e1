"""``greedy``: repeatedly append the (vehicle, line, entrance) that adds least to the objective.

For ``time`` the choice minimises the makespan after the step (so vehicles stay balanced), ties
broken by the added vehicle time. Every candidate step is scored at once in numpy; the costs of a
step are the changes of the evaluator's figures (docs/PROBLEM.md, objectives), built from the
same pieces (:mod:`farmroute.plan.costs`) and tested against it (tests/test_cost_model.py).
"""

from __future__ import annotations

import numpy as np

from farmroute.plan.costs import end_legs, vehicle_time_s
from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import ordered, register

NEAR_LINES = 48  # on a large farm a vehicle's next line is sought among the nearest to where it is
GRANULAR_MIN_LINES = 600  # from this many lines on (fewer: every free line, every step)


class GreedyBuild:
    """Routes under construction: each vehicle's last line and the entrance it left by, and its
    time so far including the drive back to its end point.

    A graph without travel-time tables (every metre at the transfer speed) prices its legs in
    seconds entry by entry as metres over the vehicle's speed, exactly as the derived tables
    would, without building one table per speed (on a large farm, gigabytes)."""

    def __init__(self, graph: TaskGraph):
        n, m = graph.n_lines, graph.n_vehicles
        self.m = m
        self.D, self.O, self.E, self.length = graph.D, graph.O, graph.E, graph.length_m
        if graph.times is None:
            self.vf = graph.transfer_speed_mps
            self.O_s, self.E_s = self.O / self.vf[:, None, None], self.E / self.vf[:, None, None]
            self.D_s, self.profile = None, np.arange(m)
        else:
            tt = graph.travel  # the same legs in seconds, per speed profile
            self.D_s, self.O_s, self.E_s, self.profile = tt.D_s, tt.O_s, tt.E_s, tt.profile
        self.near = _near_lines(self.D, NEAR_LINES) if n >= GRANULAR_MIN_LINES else None
        self.first: dict = {}  # vehicle -> lines in its first-step order (large farms)
        self.vw = graph.work_speed_mps
        self.cf, self.cw = graph.transfer_fuel_lps, graph.work_fuel_lps
        self.routes: list[list[tuple[int, int]]] = [[] for _ in range(m)]
        self.free = np.ones(n, dtype=bool)
        self.last = np.full(m, -1)
        self.exit_e = np.zeros(m, dtype=np.int64)
        self.time_k = np.zeros(m)  # including the drive back to the end

    def append_transfer(self, k: int, j: int, b: int, timed: bool = False):
        """Change of vehicle k's transfer (end leg included) when line j entered at b is appended
        (in seconds with ``timed``)."""
        O, E = (self.O_s, self.E_s) if timed else (self.O, self.E)
        if self.last[k] < 0:
            return O[k, j, b] + end_legs(E, k, j, b)
        last, x = self.last[k], self.exit_e[k]
        if timed and self.D_s is None:
            leg = self.D[last, j, x, b] / self.vf[k]
        else:
            leg = (self.D_s[self.profile[k]] if timed else self.D)[last, j, x, b]
        return leg + end_legs(E, k, j, b) - E[k, last, x]

    def append(self, k: int, j: int, b: int) -> None:
        dts = self.append_transfer(k, j, b, timed=True)
        self.time_k[k] += vehicle_time_s(dts, self.length[j], self.vw[k])
        self.routes[k].append((int(j), int(b)))
        self.free[j] = False
        self.last[k], self.exit_e[k] = j, 1 - b

    def step_transfer(self, cand: np.ndarray, timed: bool = False) -> np.ndarray:
        """(M, C, 2): :meth:`append_transfer` of every vehicle, line ``cand[c]`` and entrance."""
        ks = np.arange(self.m)
        has = self.last >= 0
        li = np.where(has, self.last, 0)
        O, E = (self.O_s, self.E_s) if timed else (self.O, self.E)
        if timed and self.D_s is not None:
            from_last = self.D_s[self.profile[:, None], li[:, None], cand[None, :], self.exit_e[:, None], :]
        else:
            from_last = self.D[li[:, None], cand[None, :], self.exit_e[:, None], :]  # (M, C, 2)
            if timed:
                from_last = from_last / self.vf[:, None, None]
        leg = np.where(has[:, None, None], from_last, O[:, cand, :])
        back_old = np.where(has, E[ks, li, self.exit_e], 0.0)
        back_new = end_legs(E, ks[:, None, None], cand[None, :, None], np.arange(2)[None, None, :])
        return leg + back_new - back_old[:, None, None]

    def step_scores(self, objective: str, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(primary, secondary) score (M, C, 2) of every candidate step: the added transfer
        (distance), the added fuel (fuel), or the makespan after the step (time)."""
        vw = self.vw[:, None, None]
        ds = self.step_transfer(cand)
        dts = self.step_transfer(cand, timed=True)
        work = self.length[cand][None, :, None]
        dt = vehicle_time_s(dts, work, vw)
        obj = Objective.of(objective)
        if obj is Objective.DISTANCE:
            return ds, dt
        if obj is Objective.FUEL:
            return self.cf[:, None, None] * dts + self.cw[:, None, None] * work / vw, ds
        # time: the makespan after the step, then the added time
        m, time_k = self.m, self.time_k
        others = np.array([np.max(np.delete(time_k, k)) if m > 1 else 0.0 for k in range(m)])
        return np.maximum(time_k[:, None, None] + dt, others[:, None, None]), dt


def _near_lines(D: np.ndarray, k: int) -> np.ndarray:
    """(N, 2, k): per line and the entrance it is left by, the ``k`` other lines nearest from
    there (by their nearer entrance)."""
    n = len(D)
    k = max(min(k, n - 1), 1)
    out = np.zeros((n, 2, k), dtype=np.int64)
    if n < 2:
        return out
    for a in range(0, n, 256):  # in blocks: (block, N, 2) at a time
        d = D[a : a + 256].min(axis=3).transpose(0, 2, 1)  # (block, exit, N)
        d[np.arange(len(d)), :, np.arange(a, a + len(d))] = np.inf
        out[a : a + 256] = np.argpartition(d, k - 1, axis=2)[:, :, :k]
    return out


def _first_order(build: GreedyBuild, objective: str, k: int) -> np.ndarray:
    """Lines in the order a vehicle that has not started takes its first: its first step's
    score does not depend on the others' routes (time: the makespan after it is the larger of
    its own time and the others', so its own time orders it)."""
    cand = np.arange(len(build.free))
    ds = build.O[k] + end_legs(build.E, k, cand[:, None], np.arange(2)[None, :])
    dts = build.O_s[k] + end_legs(build.E_s, k, cand[:, None], np.arange(2)[None, :])
    work = build.length[:, None]
    dt = vehicle_time_s(dts, work, build.vw[k])
    obj = Objective.of(objective)
    if obj is Objective.DISTANCE:
        primary, secondary = ds, dt
    elif obj is Objective.FUEL:
        primary, secondary = build.cf[k] * dts + build.cw[k] * work / build.vw[k], ds
    else:
        primary, secondary = dt, dt
    best = np.lexsort((secondary.min(axis=1), np.round(primary.min(axis=1), 9)))
    return best


def _candidates(build: GreedyBuild, objective: str) -> np.ndarray:
    """The lines scored this step: every free line, or on a large farm the free lines near each
    started vehicle's last line (where none is left near it, the free lines nearest from where
    it is) and the best free first line of each vehicle that has not started."""
    free = build.free
    if build.near is None:
        return np.flatnonzero(free)
    parts = []
    free_idx = None
    for k in range(build.m):
        if build.last[k] < 0:
            if k not in build.first:
                build.first[k] = _first_order(build, objective, k)
            order = build.first[k]
            parts.append(order[free[order]][:1])
            continue
        mine = build.near[build.last[k], build.exit_e[k]]
        mine = mine[free[mine]]
        if not len(mine):
            free_idx = np.flatnonzero(free) if free_idx is None else free_idx
            d = build.D[build.last[k], free_idx, build.exit_e[k], :].min(axis=-1)
            q = min(NEAR_LINES, len(free_idx))
            mine = free_idx[np.argpartition(d, q - 1)[:q]]
        parts.append(mine)
    return np.unique(np.concatenate(parts))


def greedy_routes(graph: TaskGraph, objective: str, fixed_first: dict | None = None) -> list[list[tuple[int, int]]]:
    """Greedy construction; ``fixed_first`` maps vehicle → (line, entrance) forced as its first task.
    From GRANULAR_MIN_LINES lines on, each step scores the free lines near the vehicles' last ones
    (:func:`_candidates`): the step then costs O(M k) instead of O(M N)."""
    build = GreedyBuild(graph)
    for k, (j, b) in (fixed_first or {}).items():
        build.append(k, j, b)
    while build.free.any():
        cand = _candidates(build, objective)
        primary, secondary = build.step_scores(objective, cand)
        flat = np.lexsort((secondary.ravel(), np.round(primary.ravel(), 9)))[0]
        k, c, b = np.unravel_index(flat, primary.shape)
        build.append(int(k), int(cand[c]), int(b))
    return build.routes


@register(
    "greedy",
    "cheapest insertion at the route ends (quick default)",
    capabilities=("fixed_first", "precedence", "speeds"),
)
def solve_greedy(
    graph: TaskGraph, objective: str, stop, seed: int, fixed_first: dict | None = None, precedence=None
) -> SolveResult:
    return ordered(
        SolveResult(Plan.from_lists(greedy_routes(graph, objective, fixed_first))), precedence, objective, fixed_first
    )


def _plot_route(D: np.ndarray, lines: np.ndarray) -> list[tuple[int, int]]:
    """One plot's lines in one sweep: from the first line across in line order (the lines of a
    plot are numbered across it), each entered at the end nearer to where the last one was left."""
    route = [(int(lines[0]), 0)]
    for j in lines[1:]:
        i, e = route[-1]
        route.append((int(j), int(np.argmin(D[i, j, 1 - e]))))
    return route


def plot_greedy_routes(
    graph: TaskGraph, objective: str, fixed_first: dict | None = None
) -> list[list[tuple[int, int]]]:
    """Greedy by whole plots, for large farms: each plot worked in one sweep (:func:`_plot_route`,
    either way round), and repeatedly the (vehicle, plot, way) that adds least to the objective
    appended, as :func:`greedy_routes` does line by line (time: the makespan after it). Each
    vehicle then works whole plots, one region of the farm. ``fixed_first`` as for
    :func:`greedy_routes` (those lines first; the rest of their plots swept like any other)."""
    build = GreedyBuild(graph)
    for k, (j, b) in (fixed_first or {}).items():
        build.append(k, j, b)
    plots: dict[str, list[int]] = {}
    for i, p in enumerate(graph.line_plot):
        if build.free[i]:
            plots.setdefault(p, []).append(i)
    sweeps = [_plot_route(build.D, np.asarray(ls)) for lines in plots.values() for ls in (lines, lines[::-1])]
    sw = _Sweeps(build, sweeps)
    taken = np.zeros(len(plots), dtype=bool)
    obj = Objective.of(objective)
    while not taken.all():
        open_s = np.flatnonzero(~taken[np.arange(len(sweeps)) // 2])
        primary, secondary = sw.scores(build, obj, open_s)  # (M, S)
        flat = np.lexsort((secondary.ravel(), np.round(primary.ravel(), 9)))[0]
        k, c = np.unravel_index(flat, primary.shape)
        for j, b in sweeps[open_s[c]]:
            build.append(int(k), j, b)
        taken[open_s[c] // 2] = True
    return build.routes


class _Sweeps:
    """The fixed part of each sweep: first and last task, metres and each vehicle's seconds
    between its lines, and its work metres."""

    def __init__(self, build: GreedyBuild, sweeps: list):
        m = build.m
        self.j0 = np.array([s[0][0] for s in sweeps])
        self.b0 = np.array([s[0][1] for s in sweeps])
        self.jn = np.array([s[-1][0] for s in sweeps])
        self.bn = np.array([s[-1][1] for s in sweeps])
        self.inner_m = np.zeros(len(sweeps))
        self.inner_s = np.zeros((m, len(sweeps)))
        self.work = np.array([build.length[[j for j, _ in s]].sum() for s in sweeps])
        for q, s in enumerate(sweeps):
            li = np.array([j for j, _ in s])
            en = np.array([b for _, b in s])
            legs = build.D[li[:-1], li[1:], 1 - en[:-1], en[1:]]
            self.inner_m[q] = legs.sum()
            if build.D_s is None:
                self.inner_s[:, q] = legs.sum() / build.vf
            else:
                self.inner_s[:, q] = build.D_s[
                    build.profile[:, None], li[None, :-1], li[None, 1:], 1 - en[None, :-1], en[None, 1:]
                ].sum(axis=1)

    def _added(self, build: GreedyBuild, cand: np.ndarray, timed: bool) -> np.ndarray:
        """(M, S): the transfer each vehicle adds with sweep ``cand`` (end leg changed)."""
        ks = np.arange(build.m)
        first = build.step_transfer(self.j0[cand], timed)  # (M, S, 2): into the first line, back from it
        into = first[ks[:, None], np.arange(len(cand))[None, :], self.b0[cand][None, :]]
        O, E = (build.O_s, build.E_s) if timed else (build.O, build.E)
        back_first = end_legs(E, ks[:, None], self.j0[cand][None, :], self.b0[cand][None, :])
        back_last = end_legs(E, ks[:, None], self.jn[cand][None, :], self.bn[cand][None, :])
        inner = self.inner_s[:, cand] if timed else self.inner_m[cand][None, :]
        return into - back_first + inner + back_last

    def scores(self, build: GreedyBuild, obj: Objective, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ds, dts = self._added(build, cand, False), self._added(build, cand, True)
        vw = build.vw[:, None]
        work = self.work[cand][None, :]
        dt = vehicle_time_s(dts, work, vw)
        if obj is Objective.DISTANCE:
            return ds, dt
        if obj is Objective.FUEL:
            return build.cf[:, None] * dts + build.cw[:, None] * work / vw, ds
        m, time_k = build.m, build.time_k
        others = np.array([np.max(np.delete(time_k, k)) if m > 1 else 0.0 for k in range(m)])
        return np.maximum(time_k[:, None] + dt, others[:, None]), dt
