"""``farmroute plan``: field and fleet files → task graph → plan → a plan folder."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from farmroute.app.common import check_plan_options, farm_name, input_files, offroad, run_solver
from farmroute.outputs.atomic import atomic_output_dir
from farmroute.outputs.plan_files import routes_feature_collection, summary_dict
from farmroute.outputs.plan_folder import PlanFolder
from farmroute.plan.evaluate import Evaluation, evaluate
from farmroute.plan.offroad import CrossCountry
from farmroute.plan.result import SolveResult
from farmroute.plan.timeline import Timeline, build_timeline
from farmroute.problem.build import Problem, build_problem
from farmroute.solvers.stop import MaxRuntime

log = logging.getLogger("farmroute")
PLAN_FORMATS = ("geojson", "isoxml", "kml", "html")


@dataclass
class PlanResult:
    problem: Problem
    result: SolveResult  # the plan and who planned it, how
    evaluation: Evaluation
    timeline: Timeline
    settings: dict | None = None  # width/headland/crs/roads overrides the field model ran with
    offroad: CrossCountry | None = None  # how much of the transfer drives cross-country

    @property
    def plan(self):
        return self.result.plan


def plan_field(
    field: str | Path,
    fleet: str | Path,
    objective: str,
    solver: str = "auto",
    seed: int = 0,
    time_limit_s: float | None = None,
    width_m: float | None = None,
    headland_m: float | None = None,
    source_crs: str | None = None,
    polish: bool = False,
    progress=None,
    allow_fallback: bool = True,
    roads: str | Path | None = None,
    free_travel: bool = True,
) -> PlanResult:
    """Read both files, build the task graph and plan it (``polish``: then improve with ls);
    ``roads`` a roads file added to the field file's, ``free_travel`` False refuses driving
    cross-country farther than the fleet's ``free_travel_max_m``."""
    check_plan_options(objective, solver, time_limit_s)
    problem = build_problem(
        field,
        fleet,
        width_m=width_m,
        headland_m=headland_m,
        source_crs=source_crs,
        roads=roads,
        free_travel=free_travel,
    )
    result = run_solver(problem.graph, objective, solver, seed, time_limit_s, progress, allow_fallback=allow_fallback)
    if polish:
        result = _polish(problem, objective, result, seed, time_limit_s)
    timeline = build_timeline(problem.graph, result.plan)
    settings = {"width_m": width_m, "headland_m": headland_m, "crs": source_crs}
    if roads is not None:
        settings["roads"] = str(roads)
    if not free_travel:
        settings["free_travel"] = False
    return PlanResult(
        problem,
        result,
        evaluate(problem.graph, result.plan),
        timeline,
        settings,
        offroad(problem.model, problem.fleet.free_travel_max_m, problem.field.path, timeline),
    )


def _polish(
    problem: Problem, objective: str, result: SolveResult, seed: int, time_limit_s: float | None
) -> SolveResult:
    """The solver's plan improved by ls: recorded as ``NAME+ls``, the fallback and checkpoint
    kept, the search's record under ``polish`` (its curve when the solver kept none)."""
    from dataclasses import replace

    from farmroute.plan.plan import validate
    from farmroute.solvers.budgets import POLISH_S
    from farmroute.solvers.ls import polish as ls_polish

    t0 = time.perf_counter()
    stop = MaxRuntime(time_limit_s if time_limit_s is not None else POLISH_S)
    polished, record = ls_polish(problem.graph, objective, result.plan, stop, seed)
    validate(problem.graph, polished)
    stats = replace(
        result.stats,
        convergence=result.stats.convergence or tuple(record.get("convergence", ())),
        details={**result.stats.details, "polish": {k: v for k, v in record.items() if k != "convergence"}},
    )
    return result.replace(
        plan=polished,
        solver=f"{result.solver}+ls",
        runtime_s=result.runtime_s + time.perf_counter() - t0,
        stats=stats,
    )


def default_plan_dir(field: str | Path, objective: str) -> Path:
    field = Path(field)
    return field.parent / f"{field.stem}-plan-{objective}"


def write_plan_dir(
    result: PlanResult,
    out: str | Path,
    force: bool,
    inputs: tuple = (),
    plot_convergence: bool = False,
    formats: tuple[str, ...] = ("geojson",),
    basemap: str | None = None,
) -> dict:
    """The plan folder (farmroute.outputs.plan_folder.FILES) written atomically: its documents,
    map.png, timeline.png and map.html, convergence.png when asked and the solver kept a curve; ``formats``
    adds taskdata.zip (``isoxml``) and routes.kml (``kml``). Returns summary.json's content."""
    from farmroute.outputs.exports import write_exports
    from farmroute.outputs.lines_geojson import plots_feature_collection
    from farmroute.parallel import aside
    from farmroute.plotting.titles import file_label

    graph, ev = result.problem.graph, result.evaluation
    summary = summary_dict(graph, result.result, ev)
    summary["inputs"] = input_files(out, result.problem.field.path, result.problem.fleet.path, result.settings)
    if result.offroad is not None:
        summary["cross_country"] = result.offroad.to_json()
    farm = farm_name(result.problem.field.path)
    plots_fc = {"type": "FeatureCollection", "name": farm, **plots_feature_collection(result.problem.model)}
    routes_fc = routes_feature_collection(graph, result.timeline)
    src = Path(result.problem.field.path)
    title = (
        f"{file_label(src)}: {result.result.label}, objective {result.result.objective} — "
        f"transfer {ev.distance_m / 1000:.2f} km, makespan {ev.makespan_s / 3600:.2f} h, "
        f"fuel {ev.total_fuel_l:.1f} L"
    )
    model = result.problem.model
    with atomic_output_dir(out, force, inputs) as tmp:
        pngs = (tmp, model.plots, result.timeline, ev, title, graph.task_kind, model.roads, model.gates.xy)
        with aside(draw_plan_pngs, *pngs):  # the maps in a second process while the rest is written
            PlanFolder.write_documents(tmp, graph, summary, routes_fc, plots_fc, result.timeline)
            extra = ["html"] + [f for f in formats if f in ("isoxml", "kml")]
            write_exports(tmp, extra, graph, summary, plots_fc, routes_fc, farm, basemap=basemap)
            if plot_convergence:
                _write_convergence(tmp, result.result)
    return summary


def draw_plan_pngs(folder: Path, plots, timeline, ev, title: str, kinds, roads, gates_xy) -> None:
    """map.png and timeline.png of a plan into ``folder``."""
    from farmroute.plotting.plan_map import save_plan_map, save_timeline_chart

    save_plan_map(folder / "map.png", plots, timeline, ev, title, kinds, roads, gates_xy)
    save_timeline_chart(folder / "timeline.png", timeline, title)


def _write_convergence(folder: Path, result: SolveResult) -> None:
    from farmroute.plotting.plan_map import save_convergence

    curve = list(result.stats.convergence)
    if curve:
        save_convergence(folder / "convergence.png", curve, result.solver, result.objective)
    else:
        log.warning("solver %s keeps no convergence curve; no convergence.png", result.solver)
