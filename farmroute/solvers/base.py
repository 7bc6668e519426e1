"""The solver interface and registry."""

from __future__ import annotations

import contextvars
import importlib
import logging
import time
from dataclasses import dataclass
from typing import Callable

from farmroute.errors import FallbackRefused, summarise_error  # noqa: F401 - re-exported for solvers
from farmroute.plan.plan import OBJECTIVES, Plan, PlanError, validate
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.stop import MaxRuntime, StoppingCriterion

SolveFn = Callable[[TaskGraph, str, StoppingCriterion, int], Plan]
log = logging.getLogger("farmroute")


@dataclass(frozen=True)
class SolverInfo:
    name: str
    fn: SolveFn
    description: str
    prepare: Callable[[str], None] | None = None  # one-off set-up (loading a model), not timed


SOLVERS: dict[str, SolverInfo] = {}
_MODULES = ("farmroute.solvers.random", "farmroute.solvers.greedy", "farmroute.solvers.oga",
            "farmroute.solvers.ls", "farmroute.solvers.ortools_solver", "farmroute.solvers.jpds")


class UnknownSolver(ValueError):
    pass


class UnsupportedSolver(ValueError):
    """A solver asked for something it cannot do (e.g. keep a vehicle's first task fixed)."""


# Whether a solver may hand over to another one when it cannot plan (set by solve()).
_ALLOW_FALLBACK: contextvars.ContextVar[bool] = contextvars.ContextVar("farmroute_allow_fallback", default=True)


def fall_back(asked: str, to: str, reason: str) -> dict:
    """The one way a solver hands over: solver ``asked`` cannot plan (``reason``) and ``to`` plans
    instead. Returns the record for ``Plan.fallback`` (``{"from", "to", "reason"}``) after a
    warning on stderr, or raises :class:`FallbackRefused` when the caller refused fallbacks.
    Call it before running ``to`` so that a refused fallback costs nothing."""
    if not _ALLOW_FALLBACK.get():
        raise FallbackRefused(asked, to, reason)
    log.warning("solver %s did not plan: %s; %s planned instead", asked, reason, to)
    return {"from": asked, "to": to, "reason": reason}



def register(name: str, description: str, prepare: Callable[[str], None] | None = None):
    def deco(fn: SolveFn) -> SolveFn:
        SOLVERS[name] = SolverInfo(name, fn, description, prepare)
        return fn
    return deco


def _takes(fn, name: str) -> bool:
    import inspect
    return name in inspect.signature(fn).parameters


def supports_fixed_first(name: str) -> bool:
    """Whether solver ``name`` can keep given (line, entrance) tasks as vehicles' first tasks."""
    info = available().get(name)
    return info is not None and _takes(info.fn, "fixed_first")


def available() -> dict[str, SolverInfo]:
    for mod in _MODULES:
        importlib.import_module(mod)
    return SOLVERS


def solve(graph: TaskGraph, objective: str, stop: StoppingCriterion | None = None, seed: int = 0,
          solver: str = "greedy", progress: Callable[[int, int, float], None] | None = None,
          fixed_first: dict[int, tuple[int, int]] | None = None, allow_fallback: bool = True,
          params: dict | None = None) -> Plan:
    """Run solver ``solver`` on ``graph`` for ``objective``; the plan is validated before return.

    ``progress(step, total, best)`` is called by iterative solvers after each iteration.
    ``fixed_first`` maps vehicle index → (line index, entrance): that task must be the vehicle's
    first, worked in that direction (replanning: a vehicle finishes the line it is in). A solver
    that cannot honour it is refused (:class:`UnsupportedSolver`).

    A solver that cannot plan (no usable network, no OR-Tools solution) hands over through
    :func:`fall_back`: the plan's ``fallback`` says from what to what and why. With
    ``allow_fallback=False`` that raises :class:`FallbackRefused` instead. ``params`` go to
    solvers that take them (``oga``/``ga``: population and generations).
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; choose one of {', '.join(OBJECTIVES)}")
    solvers = available()
    if solver not in solvers:
        raise UnknownSolver(f"unknown solver {solver!r}; choose one of {', '.join(sorted(solvers))}")
    stop = stop if stop is not None else MaxRuntime(10.0)
    info = solvers[solver]
    if info.prepare is not None:
        info.prepare(objective)  # e.g. import torch and load the network: once per process
    t0 = time.perf_counter()
    if hasattr(stop, "start"):
        stop.start()  # a time limit counts the solver's set-up too
    fn = info.fn
    kwargs = {}
    if _takes(fn, "progress"):
        kwargs["progress"] = progress
    if params:
        if not _takes(fn, "params"):
            raise UnsupportedSolver(f"solver {solver!r} takes no parameters (given: {', '.join(sorted(params))})")
        kwargs["params"] = params
    if fixed_first:
        fixed_first = _check_fixed_first(graph, fixed_first)
        if not _takes(fn, "fixed_first"):
            able = sorted(n for n in solvers if supports_fixed_first(n))
            raise UnsupportedSolver(f"solver {solver!r} cannot keep a vehicle's first task fixed (needed to "
                                    f"replan); choose one of {', '.join(able)}")
        kwargs["fixed_first"] = fixed_first
    token = _ALLOW_FALLBACK.set(allow_fallback)
    try:
        plan = fn(graph, objective, stop, seed, **kwargs)
    finally:
        _ALLOW_FALLBACK.reset(token)
    runtime = time.perf_counter() - t0
    validate(graph, plan)
    for k, task in (fixed_first or {}).items():
        if not plan.routes[k] or plan.routes[k][0] != task:
            raise PlanError(f"solver {solver} did not keep vehicle {graph.vehicles[k].name}'s first task "
                            f"{graph.line_ids[task[0]]} (entrance {task[1]})")
    return plan.with_meta(solver=solver, objective=objective, seed=seed, runtime_s=runtime)


def _check_fixed_first(graph: TaskGraph, fixed_first: dict) -> dict[int, tuple[int, int]]:
    out = {}
    for k, (i, e) in fixed_first.items():
        k, i, e = int(k), int(i), int(e)
        if not (0 <= k < graph.n_vehicles and 0 <= i < graph.n_lines and e in (0, 1)):
            raise ValueError(f"fixed first task {(i, e)} of vehicle {k} does not fit the task graph")
        out[k] = (i, e)
    lines = [i for i, _ in out.values()]
    if len(set(lines)) < len(lines):
        raise ValueError("a line is fixed as the first task of two vehicles")
    return out
