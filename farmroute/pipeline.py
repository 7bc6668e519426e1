"""The library functions behind the commands: field → task graph → plan → files."""

from __future__ import annotations

import math

from dataclasses import dataclass
from pathlib import Path

from farmroute.errors import InputError
from farmroute.outputs.atomic import atomic_output_dir, write_json
from farmroute.outputs.plan_files import routes_feature_collection, summary_dict, write_plan_csv
from farmroute.plan.evaluate import Evaluation, evaluate
from farmroute.plan.plan import OBJECTIVES, Plan
from farmroute.plan.timeline import Timeline, build_timeline
from farmroute.problem.build import Problem, build_problem
from farmroute.solvers import available, solve
from farmroute.solvers.stop import MaxRuntime


@dataclass
class PlanResult:
    problem: Problem
    plan: Plan
    evaluation: Evaluation
    timeline: Timeline


def check_plan_options(objective: str, solver: str, time_limit_s: float | None) -> None:
    if objective not in OBJECTIVES:
        raise InputError(f"unknown objective {objective!r}", item="--objective",
                         fix=f"choose one of {', '.join(OBJECTIVES)}")
    names = sorted(available())
    if solver not in names:
        raise InputError(f"unknown solver {solver!r}", item="--solver", fix=f"choose one of {', '.join(names)}")
    if time_limit_s is not None and not (time_limit_s >= 0 and math.isfinite(time_limit_s)):
        raise InputError(f"time limit {time_limit_s:g} s is negative or not a number", item="--time-limit",
                         fix="give a time limit in seconds ≥ 0")


def plan_field(field: str | Path, fleet: str | Path, objective: str, solver: str = "greedy", seed: int = 0,
               time_limit_s: float | None = None, width_m: float | None = None, headland_m: float | None = None,
               source_crs: str | None = None) -> PlanResult:
    check_plan_options(objective, solver, time_limit_s)
    problem = build_problem(field, fleet, width_m=width_m, headland_m=headland_m, source_crs=source_crs)
    stop = MaxRuntime(time_limit_s if time_limit_s is not None else 10.0)
    plan = solve(problem.graph, objective, stop=stop, seed=seed, solver=solver)
    ev = evaluate(problem.graph, plan)
    return PlanResult(problem, plan, ev, build_timeline(problem.graph, plan))


def write_plan_dir(result: PlanResult, out: str | Path, force: bool, inputs: tuple = ()) -> dict:
    """Write summary.json, task_graph.json, routes.geojson, plan.csv and map.png atomically."""
    from farmroute.plotting.plan_map import save_plan_map

    graph = result.problem.graph
    summary = summary_dict(graph, result.plan, result.evaluation)
    with atomic_output_dir(out, force, inputs) as tmp:
        write_json(tmp / "summary.json", summary)
        write_json(tmp / "task_graph.json", graph.to_json_dict(), compact=True)
        write_json(tmp / "routes.geojson", routes_feature_collection(graph, result.timeline), compact=True)
        write_plan_csv(tmp / "plan.csv", graph, result.timeline)
        ev = result.evaluation
        src = Path(result.problem.field.path)
        title = (f"{src.parent.name}/{src.name}: {result.plan.solver}, objective {result.plan.objective} — "
                 f"transfer {ev.distance_m / 1000:.2f} km, makespan {ev.makespan_s / 3600:.2f} h, "
                 f"fuel {ev.total_fuel_l:.1f} L")
        save_plan_map(tmp / "map.png", result.problem.model.active_plots, result.timeline, ev, title)
    return summary


def default_plan_dir(field: str | Path, objective: str) -> Path:
    field = Path(field)
    return field.parent / f"{field.stem}-plan-{objective}"
