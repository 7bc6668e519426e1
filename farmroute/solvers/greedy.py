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


class GreedyBuild:
    """Routes under construction: each vehicle's last line and the entrance it left by, and its
    time so far including the drive back to its end point."""

    def __init__(self, graph: TaskGraph):
        n, m = graph.n_lines, graph.n_vehicles
        self.m = m
        self.D, self.O, self.E, self.length = graph.D, graph.O, graph.E, graph.length_m
        tt = graph.travel  # the same legs in seconds, per speed profile
        self.D_s, self.O_s, self.E_s, self.profile = tt.D_s, tt.O_s, tt.E_s, tt.profile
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
        D, O, E = (self.D_s[self.profile[k]], self.O_s, self.E_s) if timed else (self.D, self.O, self.E)
        if self.last[k] < 0:
            return O[k, j, b] + end_legs(E, k, j, b)
        last, x = self.last[k], self.exit_e[k]
        return D[last, j, x, b] + end_legs(E, k, j, b) - E[k, last, x]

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
        if timed:
            from_last = self.D_s[self.profile[:, None], li[:, None], cand[None, :], self.exit_e[:, None], :]
        else:
            from_last = self.D[li[:, None], cand[None, :], self.exit_e[:, None], :]  # (M, C, 2)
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


def greedy_routes(graph: TaskGraph, objective: str, fixed_first: dict | None = None) -> list[list[tuple[int, int]]]:
    """Greedy construction; ``fixed_first`` maps vehicle → (line, entrance) forced as its first task."""
    build = GreedyBuild(graph)
    for k, (j, b) in (fixed_first or {}).items():
        build.append(k, j, b)
    while build.free.any():
        cand = np.flatnonzero(build.free)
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
