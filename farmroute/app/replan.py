"""``farmroute replan``: a written plan, replanned from a moment on with vehicles withdrawn or
plots added (the two-phase protocol in docs/PROBLEM.md); the phase-2 plan folder with
replan.json and maps of both phases."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from farmroute.app.common import (
    check_plan_options,
    farm_name,
    input_files,
    offroad,
    relative_to,
    run_solver,
    sha256,
)
from farmroute.dynamic import Phase1, Phase2
from farmroute.errors import InputError
from farmroute.outputs.atomic import atomic_output_dir, write_json
from farmroute.outputs.plan_files import routes_feature_collection, summary_dict
from farmroute.outputs.plan_folder import PlanFolder
from farmroute.plan.evaluate import Evaluation, evaluate
from farmroute.plan.offroad import CrossCountry
from farmroute.plan.plan import OBJECTIVES
from farmroute.plan.result import SolveResult
from farmroute.plan.timeline import Timeline, build_timeline, format_duration
from farmroute.solvers import available

log = logging.getLogger("farmroute")


@dataclass
class ReplanResult:
    plan_dir: Path
    phase1: Phase1
    phase2: Phase2
    result: SolveResult  # phase 2, on phase2.graph
    evaluation: Evaluation  # phase 2
    timeline: Timeline  # phase 2, on the operation's clock (from T)
    report: dict  # replan.json
    inputs: dict  # the field/fleet/added files used
    offroad: CrossCountry | None = None  # phase 2's cross-country transfer


def _recorded_inputs(pdir: PlanFolder, field: str | Path | None, fleet: str | Path | None) -> tuple[Path, Path, dict]:
    rec = pdir.summary.get("inputs") or {}
    fix = "give them with {opt:field} FIELD {opt:fleet} FLEET"
    paths = []
    for key, given in (("field", field), ("fleet", fleet)):
        if given is not None:
            paths.append(Path(given))
            continue
        if not rec.get(key):
            raise InputError(
                f"summary.json does not name the {key} file the plan was made from (a plan written "
                "by an older farmroute)",
                path=pdir.path / "summary.json",
                fix=fix,
            )
        f = (pdir.path / rec[key]).resolve()
        if not f.exists():
            raise InputError(
                f"the plan's {key} file {rec[key]} (relative to the plan folder) is not there", path=pdir.path, fix=fix
            )
        paths.append(f)
        if rec.get(f"{key}_sha256") and sha256(f) != rec[f"{key}_sha256"]:
            log.warning("%s changed since the plan was made; the lines are checked against the plan", f)
    return paths[0], paths[1], rec


def _recorded_roads(pdir: PlanFolder, rec: dict, given: str | Path | None) -> Path | None:
    """The roads file: the one given, else the one the plan was made with (relative to its folder)."""
    if given is not None:
        return Path(given)
    if not rec.get("roads"):
        return None
    f = (pdir.path / rec["roads"]).resolve()
    if not f.exists():
        raise InputError(
            f"the plan's roads file {rec['roads']} (relative to the plan folder) is not there",
            path=pdir.path,
            fix="give it with {opt:roads} FILE",
        )
    if rec.get("roads_sha256") and sha256(f) != rec["roads_sha256"]:
        log.warning("%s changed since the plan was made", f)
    return f


def _moment(pdir: PlanFolder, at: str) -> float:
    """The moment ``at`` in seconds; a folder written by replan is refused."""
    from farmroute.plan.timeline import parse_time

    if pdir.summary.get("replan"):
        raise InputError(
            "this folder was written by 'farmroute replan'; replanning a replan is not supported",
            path=pdir.path,
            fix="replan the original plan folder (replan.json names it) at the later moment",
        )
    try:
        return parse_time(at, pdir.timeline.makespan_s)
    except ValueError:
        raise InputError(
            f"cannot read the moment {at!r}",
            param="at",
            fix="give e.g. 50% (of the planned makespan), 2h15m, 90m, 5400s or 1:30:00",
        ) from None


def _solver_and_objective(
    pdir: PlanFolder, solver: str | None, objective: str | None, time_limit_s: float | None
) -> tuple[str, str]:
    """Phase 2's solver and objective: those given, else the plan's (greedy when the plan's solver
    cannot keep a vehicle's first task fixed, which replanning needs)."""
    from farmroute.solvers import supports_fixed_first
    from farmroute.solvers.base import FIXED_FIRST, able

    planned = pdir.result
    objective = objective or (planned.objective if planned.objective in OBJECTIVES else "time")
    if solver is None:
        base = (planned.solver or "").split("+")[0]
        solver = base if base in available() and supports_fixed_first(base) else "greedy"
        log.info("replanning with solver %s, objective %s (the plan's unless given)", solver, objective)
    check_plan_options(objective, solver, time_limit_s)
    if not supports_fixed_first(solver):
        raise InputError(
            f"solver {solver!r} cannot keep a vehicle's first task fixed, which replanning needs",
            param="solver",
            fix=f"choose one of {', '.join(able(FIXED_FIRST))}",
        )
    return solver, objective


def replan(
    plan_dir: str | Path,
    at: str,
    remove: tuple[str, ...] = (),
    add_plots: str | Path | None = None,
    solver: str | None = None,
    objective: str | None = None,
    seed: int = 0,
    time_limit_s: float | None = None,
    field: str | Path | None = None,
    fleet: str | Path | None = None,
    progress=None,
    allow_fallback: bool = True,
    roads: str | Path | None = None,
    free_travel: bool | None = None,
) -> ReplanResult:
    """Replan a written plan at moment ``at`` (``50%``, ``2h15m``, …): vehicles withdrawn, plots
    added; the phase-2 plan with the chosen solver and the figures over both phases. ``roads``
    and ``free_travel`` default to what the plan was made with."""
    from farmroute.dynamic import build_phase2, check_changes, replan_report, solve_phase2
    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet
    from farmroute.plan.plan import validate
    from farmroute.problem.build import with_roads

    pdir = PlanFolder.read(plan_dir)
    t_s = _moment(pdir, at)
    remove = tuple(dict.fromkeys(remove))
    check_changes(pdir.graph, pdir.timeline, t_s, remove)
    solver, objective = _solver_and_objective(pdir, solver, objective, time_limit_s)
    field_path, fleet_path, rec = _recorded_inputs(pdir, field, fleet)
    fleet_in = load_fleet(fleet_path)
    roads_path = _recorded_roads(pdir, rec, roads)
    free = rec.get("free_travel", True) if free_travel is None else free_travel
    field_in = with_roads(read_field_file(field_path, source_crs=rec.get("crs")), roads_path, rec.get("crs"))
    added = read_field_file(add_plots) if add_plots is not None else None
    phase1 = Phase1(
        field_in, fleet_in, pdir.graph, pdir.plan, pdir.timeline, rec.get("width_m"), rec.get("headland_m"), free
    )
    p2 = build_phase2(phase1, t_s, remove, added)
    from farmroute.plan.stops import Infeasible

    try:
        res2 = solve_phase2(
            p2,
            lambda g, ff: run_solver(
                g, objective, solver, seed, time_limit_s, progress, fixed_first=ff, allow_fallback=allow_fallback
            ),
            objective,
        )
    except Infeasible as exc:  # tanks and shifts: what a vehicle under way at T must still do does not fit its day
        raise InputError(
            f"at {format_duration(t_s)} h the plan cannot go on: {exc}",
            param="at",
            fix="replan at another moment, or withdraw the vehicle later",
        ) from None
    res2 = res2.replace(objective=objective, solver=res2.solver if res2.solver != "none" else solver)
    validate(p2.graph, res2.plan)
    ev2 = evaluate(p2.graph, res2.plan)
    tl2 = build_timeline(p2.graph, res2.plan, start_s=t_s)
    used = {
        "plan_dir": str(pdir.path),
        "field": str(field_path),
        "fleet": str(fleet_path),
        "added_plots": str(add_plots) if add_plots is not None else None,
        "at": at,
        "width_m": rec.get("width_m"),
        "headland_m": rec.get("headland_m"),
        "crs": rec.get("crs"),
        "roads": None if roads_path is None else str(roads_path),
        "free_travel": free,
    }
    report = replan_report(phase1, p2, res2, ev2, planned_totals=pdir.summary.get("totals"))
    cc = offroad(p2.model, fleet_in.free_travel_max_m, field_path, tl2)
    return ReplanResult(pdir.path, phase1, p2, res2, ev2, tl2, report, used, cc)


def default_replan_dir(plan_dir: str | Path) -> Path:
    plan_dir = Path(plan_dir)
    return plan_dir.parent / f"{plan_dir.name}-replan"


def _both_phases(result: ReplanResult) -> Timeline:
    """Each vehicle's segments of phase 1 up to T, then of phase 2 (for the timeline chart)."""
    before = result.phase1.timeline.until(result.phase2.t_s)
    segs = tuple(a + b for a, b in zip(before.segments, result.timeline.segments))
    return Timeline(before.vehicle_names, before.line_ids, segs, before.start_xy, result.timeline.end_xy)


def write_replan_dir(result: ReplanResult, out: str | Path, force: bool) -> dict:
    """The same files as a plan (for phase 2; routes on the operation's clock) plus replan.json
    and maps of both phases: map.png and map.html (phase 1, driven up to T, in grey; phase 2 per
    vehicle in its colour), timeline.png (both phases on the clock). Returns replan.json's content."""
    from farmroute.outputs.lines_geojson import plots_feature_collection
    from farmroute.plotting.plan_map import save_timeline_chart
    from farmroute.plotting.replan_map import save_replan_map
    from farmroute.plotting.web_map import save_web_map

    graph = result.phase2.graph
    used = result.inputs
    summary = summary_dict(graph, result.result, result.evaluation)
    summary["replan"] = {
        "plan_dir": relative_to(result.plan_dir, out),
        "t_s": round(result.phase2.t_s, 3),
        "note": "phase 2 only: figures from T on (times are durations from T); "
        "routes.geojson and plan.csv are on the operation's clock; replan.json has "
        "both phases",
    }
    settings = {k: used[k] for k in ("width_m", "headland_m", "crs")}
    if used.get("roads"):
        settings["roads"] = used["roads"]
    if used.get("free_travel") is False:
        settings["free_travel"] = False
    summary["inputs"] = input_files(out, used["field"], used["fleet"], settings)
    if result.offroad is not None:
        summary["cross_country"] = result.offroad.to_json()
    report = dict(result.report)
    report["inputs"] = {
        "plan_dir": relative_to(result.plan_dir, out),
        "field": relative_to(used["field"], out),
        "fleet": relative_to(used["fleet"], out),
        "added_plots": relative_to(used["added_plots"], out) if used["added_plots"] else None,
        "at": used["at"],
        "roads": relative_to(used["roads"], out) if used.get("roads") else None,
    }
    inputs = tuple(x for x in (used["field"], used["fleet"], used["added_plots"]) if x) + (
        result.plan_dir / "summary.json",
    )
    p1, p2 = result.phase1, result.phase2
    routes_fc = routes_feature_collection(graph, result.timeline)
    # map.html: phase 1 is what was driven up to T (on the plan's graph, as map.png draws it)
    phase1_fc = routes_feature_collection(p1.graph, p1.timeline.until(p2.t_s))
    farm = farm_name(used["field"])
    plots_fc = {"type": "FeatureCollection", "name": farm, **plots_feature_collection(p2.model)}
    with atomic_output_dir(out, force, inputs) as tmp:
        PlanFolder.write_documents(tmp, graph, summary, routes_fc, plots_fc, result.timeline)
        write_json(tmp / "replan.json", report)
        save_replan_map(tmp / "map.png", result, report)
        chart_title = f"replan at T = {format_duration(p2.t_s)} h: phase 1 up to T, phase 2 from T"
        save_timeline_chart(tmp / "timeline.png", _both_phases(result), chart_title, mark_s=p2.t_s)
        save_web_map(
            tmp / "map.html",
            plots_fc,
            routes_fc,
            summary["vehicles"],
            _entrances(p1, p2),
            _title(farm, p2.t_s, report),
            phase1_routes_fc=phase1_fc,
        )
    return report


def _entrances(p1: Phase1, p2: Phase2) -> list[tuple]:
    """Every line's two ends for map.html: the plan's lines and the added ones (not the phase-2
    rests of lines cut at T)."""
    import numpy as np

    def line_ends(g, lines):
        e = np.round(np.asarray(g.entrances_lonlat, dtype=float), 7)
        return [(g.line_ids[i], k, float(e[i, k, 0]), float(e[i, k, 1])) for i in lines for k in (0, 1)]

    return line_ends(p1.graph, range(len(p1.graph.line_ids))) + line_ends(
        p2.graph, [i for i, kind in enumerate(p2.kind) if kind == "added"]
    )


def _title(farm: str, t_s: float, report: dict) -> str:
    from farmroute.plan.timeline import format_duration

    changes = []
    if report["changes"]["removed_vehicles"]:
        changes.append("withdrawn " + ", ".join(report["changes"]["removed_vehicles"]))
    if report["changes"]["added_plots"]:
        changes.append("added plots " + ", ".join(report["changes"]["added_plots"]))
    frac = report.get("t_fraction_of_planned_makespan")
    tot = report["total"]
    return (
        f"{farm}: replanned at {format_duration(t_s)} h"
        f"{f' ({100 * frac:.0f}% of the plan)' if frac is not None else ''}"
        f"{'; ' + '; '.join(changes) if changes else ''} — phase 2: {report['phase2']['solver']}, "
        f"objective {report['phase2']['objective']} — both phases: transfer "
        f"{tot['transfer_distance_m'] / 1000:.2f} km, makespan {tot['makespan_s'] / 3600:.2f} h, "
        f"fuel {tot['fuel_l']:.1f} L"
    )
