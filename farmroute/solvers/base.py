"""The solver interface and registry."""

from __future__ import annotations

import contextvars
import importlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from farmroute.errors import FallbackRefused, summarise_error  # noqa: F401 - re-exported for solvers
from farmroute.plan.plan import OBJECTIVES, PlanError, validate
from farmroute.plan.precedence import Precedence, fixed_tasks, schedule
from farmroute.plan.result import Fallback, SolveResult, SolveStats  # noqa: F401 - re-exported for solvers
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.stop import MaxRuntime, StoppingCriterion

SolveFn = Callable[..., SolveResult]
log = logging.getLogger("farmroute")


# What a solver may declare it supports, at registration; solve() checks a request against it in
# one place (the next issues add precedence between tasks, tank capacity, shift limits).
FIXED_FIRST = "fixed_first"
PRECEDENCE = "precedence"
RESOURCES = "resources"
SPEEDS = "speeds"
CAPABILITIES = {
    SPEEDS: "road and field speeds (legs timed on each vehicle's speed profile, docs/PROBLEM.md "
    "'Speeds'; needed when a fleet gives field_speed_kmh or a road's cap or maxspeed is below a "
    "vehicle's transfer speed)",
    RESOURCES: "tanks and working days planned by the solver itself (others plan the task sequence "
    "and get the best stops for it, farmroute.plan.stops)",
    FIXED_FIRST: "keeping given (line, entrance) tasks as vehicles' first tasks (needed to replan)",
    PRECEDENCE: "headland rounds after (or before) their plot's lines (headland: last / first)",
    "params": "solver parameters (solve(params=...))",
    "progress": "progress reports (solve(progress=...))",
}


@dataclass(frozen=True)
class SolverInfo:
    name: str
    fn: SolveFn
    description: str
    prepare: Callable[[TaskGraph, str], None] | None = None  # one-off set-up (loading a model), not timed
    capabilities: frozenset[str] = frozenset()  # keys of CAPABILITIES, declared at registration


SOLVERS: dict[str, SolverInfo] = {}
_MODULES = (
    "farmroute.solvers.random",
    "farmroute.solvers.greedy",
    "farmroute.solvers.oga",
    "farmroute.solvers.ls",
    "farmroute.solvers.ortools_solver",
    "farmroute.solvers.pyvrp_solver",
    "farmroute.solvers.jpds",
)


class OptionalSolverMissing(RuntimeError):
    """An optional solver's library is not installed (its extra names the install)."""


class UnknownSolver(ValueError):
    pass


class UnsupportedSolver(ValueError):
    """A solver asked for something it cannot do (e.g. keep a vehicle's first task fixed)."""


# Whether a solver may hand over to another one when it cannot plan (set by solve()).
_ALLOW_FALLBACK: contextvars.ContextVar[bool] = contextvars.ContextVar("farmroute_allow_fallback", default=True)


def fall_back(asked: str, to: str, reason: str) -> Fallback:
    """The one way a solver hands over: solver ``asked`` cannot plan (``reason``) and ``to`` plans
    instead. Returns the record for ``SolveResult.fallback`` after a warning on stderr, or raises
    :class:`FallbackRefused` when the caller refused fallbacks. Call it before running ``to`` so
    that a refused fallback costs nothing."""
    if not _ALLOW_FALLBACK.get():
        raise FallbackRefused(asked, to, reason)
    log.warning("solver %s did not plan: %s; %s planned instead", asked, reason, to)
    return Fallback(asked, to, reason)


def register(
    name: str,
    description: str,
    prepare: Callable[[TaskGraph, str], None] | None = None,
    capabilities: tuple[str, ...] | frozenset[str] = (),
):
    """Register solver ``fn(graph, objective, stop, seed, **kw) -> SolveResult`` under ``name``
    (the result's plan, stats and fallback; solve() adds the run's record). ``capabilities``
    (keys of CAPABILITIES) say what it supports; each is passed as the keyword of the same name
    (``fixed_first=``, ``params=``, ``progress=``), which the function must accept (checked here,
    once); ``resources`` instead hands it the task graph with its tanks and shifts (others get
    ``graph.base``); ``speeds`` says it plans on the graph's travel-time tables (``graph.travel``)."""
    caps = frozenset(capabilities)

    def deco(fn: SolveFn) -> SolveFn:
        import inspect

        unknown = caps - CAPABILITIES.keys()
        if unknown:
            raise ValueError(f"solver {name}: unknown capabilities {sorted(unknown)}")
        missing = sorted(c for c in caps - {RESOURCES, SPEEDS} if c not in inspect.signature(fn).parameters)
        if missing:
            raise ValueError(f"solver {name} declares {missing} but its function takes no such keyword")
        SOLVERS[name] = SolverInfo(name, fn, description, prepare, caps)
        return fn

    return deco


def supports(name: str, capability: str) -> bool:
    """Whether solver ``name`` declared ``capability``."""
    info = available().get(name)
    return info is not None and capability in info.capabilities


def able(capability: str) -> list[str]:
    """The solvers that declared ``capability``, sorted."""
    return sorted(n for n, info in available().items() if capability in info.capabilities)


def supports_fixed_first(name: str) -> bool:
    """Whether solver ``name`` can keep given (line, entrance) tasks as vehicles' first tasks."""
    return supports(name, FIXED_FIRST)


def require(name: str, needed: set[str]) -> None:
    """The one check of a request against what solver ``name`` declared: UnsupportedSolver
    naming what is missing and which solvers can do it."""
    info = available()[name]
    for cap in sorted(needed - info.capabilities):
        if cap == FIXED_FIRST:
            raise UnsupportedSolver(
                f"solver {name!r} cannot keep a vehicle's first task fixed (needed to "
                f"replan); choose one of {', '.join(able(cap))}"
            )
        raise UnsupportedSolver(
            f"solver {name!r} does not support {CAPABILITIES[cap]}; choose one of {', '.join(able(cap)) or '(none)'}"
        )


def available() -> dict[str, SolverInfo]:
    for mod in _MODULES:
        importlib.import_module(mod)
    return SOLVERS


def solve(
    graph: TaskGraph,
    objective: str,
    stop: StoppingCriterion | None = None,
    seed: int = 0,
    solver: str = "greedy",
    progress: Callable[[int, int, float], None] | None = None,
    fixed_first: dict[int, tuple[int, int]] | None = None,
    allow_fallback: bool = True,
    params: dict | None = None,
) -> SolveResult:
    """Run solver ``solver`` on ``graph`` for ``objective``: the validated plan with its record
    (solver, objective, seed, runtime, iterations, the solver's stats, a fallback).

    ``progress(step, total, best)`` is called by iterative solvers after each iteration.
    ``fixed_first`` maps vehicle index → (line index, entrance): that task must be the vehicle's
    first, worked in that direction (replanning: a vehicle finishes the line it is in). A solver
    that cannot honour it is refused (:class:`UnsupportedSolver`).

    A solver that cannot plan (no usable network, no OR-Tools solution) hands over through
    :func:`fall_back`: the result's ``fallback`` says from what to what and why. With
    ``allow_fallback=False`` that raises :class:`FallbackRefused` instead. ``params`` go to
    solvers that take them (``oga``/``ga``: population and generations).
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; choose one of {', '.join(OBJECTIVES)}")
    solvers = available()
    if solver not in solvers:
        raise UnknownSolver(f"unknown solver {solver!r}; choose one of {', '.join(sorted(solvers))}")
    from farmroute.solvers.budgets import SOLVE_DEFAULT_S

    stop = stop if stop is not None else MaxRuntime(SOLVE_DEFAULT_S)
    info = solvers[solver]
    precedence = Precedence.of(graph)
    needed = ({"params"} if params else set()) | ({FIXED_FIRST} if fixed_first else set())
    needed |= {PRECEDENCE} if precedence.any else set()
    needed |= {SPEEDS} if graph.times is not None else set()
    require(solver, needed)
    if info.prepare is not None:
        info.prepare(graph, objective)  # e.g. import torch and load the network: once per process
    t0 = time.perf_counter()
    stop.start()  # a time limit counts the solver's set-up too
    fn = info.fn
    kwargs: dict = {}
    if "progress" in info.capabilities:
        kwargs["progress"] = progress
    if params:
        kwargs["params"] = params
    if fixed_first:
        fixed_first = _check_fixed_first(graph, fixed_first)
        kwargs["fixed_first"] = fixed_first
    if precedence.any:
        kwargs["precedence"] = precedence
    token = _ALLOW_FALLBACK.set(allow_fallback)
    # a solver that does not plan tanks and days plans the sequence; the stops come after
    sees = graph if RESOURCES in info.capabilities else graph.base
    if sees is not graph:
        kwargs.pop("precedence", None)
        if precedence.any:
            kwargs["precedence"] = Precedence.of(sees)
    try:
        result = fn(sees, objective, stop, seed, **kwargs)
    finally:
        _ALLOW_FALLBACK.reset(token)
    plan = result.plan
    validate(graph, plan)
    if graph.has_resources:
        plan = _with_stops(graph, plan, objective, solver, frozenset(fixed_first or ()))
        result = result.replace(plan=plan)
    runtime = time.perf_counter() - t0
    if precedence.any and not graph.has_resources:
        schedule(graph, plan, precedence=precedence)  # Deadlock (a PlanError) when it cannot be driven
    for k, task in (fixed_first or {}).items():
        if not plan.routes[k] or plan.routes[k][0] != task:
            raise PlanError(
                f"solver {solver} did not keep vehicle {graph.vehicles[k].name}'s first task "
                f"{graph.line_ids[task[0]]} (entrance {task[1]})"
            )
    return result.replace(solver=solver, objective=objective, seed=seed, runtime_s=runtime)


def _with_stops(graph: TaskGraph, plan, objective: str, solver: str, keep: frozenset[int]):
    """The plan with its service stops and day breaks, driven once: an empty tank or an
    overlong day is a solver's error. Unless the solver placed them, the routes go to the
    vehicles that suit them best (``assign_routes``; the vehicles in ``keep`` keep theirs) and
    the stops are placed."""
    from farmroute.plan.evaluate import evaluate
    from farmroute.plan.stops import assign_routes

    if plan.stops is None:
        plan = assign_routes(graph, plan, objective, keep)
    use = evaluate(graph, plan).use
    assert use is not None
    if use.violations:
        raise PlanError(f"solver {solver}'s plan cannot be driven: {use.violations[0]}")
    return plan


def ordered(
    result: SolveResult,
    precedence: Precedence | None,
    objective: str,
    fixed_first: dict | None = None,
    alternatives: tuple = (),
) -> SolveResult:
    """The result with its plan ordered for the headland precedence, for the solvers that plan
    without it and order afterwards (:meth:`Precedence.order`: the better for ``objective`` of
    the plan repaired in place and of the rounds moved to the vehicle finishing their plot; the
    same for ``alternatives``, plans the solver also had, e.g. its start)."""
    if precedence is None or not precedence.any:
        return result
    keep = fixed_tasks(fixed_first)  # a vehicle's fixed first task stays first
    return result.replace(plan=precedence.order(result.plan, objective, keep=keep, alternatives=alternatives))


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
